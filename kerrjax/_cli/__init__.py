"""The `kerrjax` command line (`kerrjax paper`, `grasp`, `roll`, `workspace`)."""

from .main import main as main

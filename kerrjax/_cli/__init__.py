"""The `kerrjax` command line (`kerrjax paper`, `grasp`, `design`, `roll`, `workspace`)."""

from .main import main as main

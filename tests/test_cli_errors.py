"""Every failure of the `kerrjax` command is one line on stderr and a non-zero exit status, never
a traceback (issue 19, item 6): an unusable `--out`, missing, unreadable, huge, deeply nested or
malformed files, unknown keys at every level, strings where numbers belong, usage errors, and
the safety net for anything unexpected. Each case fails before anything is computed: the
fixture `nothing_computed` makes every computation of the commands raise."""

import contextlib
import importlib
import io
import json
import pathlib
import re
import subprocess
import sys
import tomllib

import pytest

import kerrjax as kj
from kerrjax._cli import main

CLI = importlib.import_module("kerrjax._cli.main")  # the module (`kerrjax._cli.main` is main())

ROOT = pathlib.Path(__file__).resolve().parents[1]
DESIGN = ROOT / "experiments" / "designs" / "ellipsoid.toml"
FRAME = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
GRASP = {
    "contacts": [
        {"position": [0, -1, 0], "frame": FRAME, "model": "soft"},
        {"position": [0, 1, 0], "normal": [0, -1, 0], "model": "soft"},
    ],
    "mu": 0.25,
    "mu_t": 0.5,
    "F": [0, 1, 1, 0, 0, 0],
}
COMMANDS_WITH_OUT = ["paper", "roll", "workspace", "design"]


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _fails(argv, *patterns, rc=2) -> str:
    """Run `kerrjax argv`: exit status `rc`, one line on stderr matching each pattern."""
    code, out, err = _run(argv)
    assert code == rc, (code, out, err)
    assert "Traceback" not in out + err, err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    for p in patterns:
        assert re.search(p, err), (p, err)
    return err


@pytest.fixture
def nothing_computed(monkeypatch):
    """Every computation the commands start raises: a case that passes failed before them."""

    def fail(*args, **kwargs):
        raise AssertionError("computation started for an invalid command line or file")

    import kerrjax._grasp.grasp_file as gf

    monkeypatch.setattr(CLI, "_grasp_job", fail)
    monkeypatch.setattr(CLI, "_section", fail)
    monkeypatch.setattr(gf, "contact_frame", fail)
    for name in ("grasp_matrix", "internal_forces", "design_grasp", "Ellipsoid"):
        monkeypatch.setattr(kj, name, fail)


def _design() -> dict:
    return tomllib.loads(DESIGN.read_text())


def _argv(cmd, out):
    """A command line of `cmd` with `--out out` (for `design`: the shipped, valid example)."""
    return [cmd, str(DESIGN), "--out", str(out)] if cmd == "design" else [cmd, "--out", str(out)]


# ---------------------------------------------------------------------------------- --out


@pytest.mark.parametrize("cmd", COMMANDS_WITH_OUT)
def test_out_is_an_existing_file(tmp_path, nothing_computed, cmd):
    f = tmp_path / "file.txt"
    f.write_text("x")
    pattern = rf"^kerrjax {cmd}: `--out` must be a folder, got .*, an existing file$"
    err = _fails(_argv(cmd, f), pattern)
    assert str(f) in err


@pytest.mark.parametrize("cmd", COMMANDS_WITH_OUT)
def test_out_under_a_regular_file(tmp_path, nothing_computed, cmd):
    f = tmp_path / "file.txt"
    f.write_text("x")
    _fails(_argv(cmd, f / "sub" / "dir"), r"`--out` must be a folder that can be created, got .*")


@pytest.mark.skipif(not pathlib.Path("/proc/self").is_dir(), reason="no /proc")
@pytest.mark.parametrize("cmd", COMMANDS_WITH_OUT)
@pytest.mark.parametrize("out", ["/proc/kerrjax-test/out", "/proc"])
def test_out_in_proc(nothing_computed, cmd, out):
    # /proc refuses new folders and files even to root, for whom permissions do not count
    _fails(_argv(cmd, out), r"`--out` must be a folder that can be (created|written), got '/proc")


def test_out_before_the_subcommand(tmp_path, nothing_computed):
    f = tmp_path / "file.txt"
    f.write_text("x")
    _fails(["--out", str(f), "roll"], r"^kerrjax roll: `--out` must be a folder")
    _fails(["--out", str(f)], r"^kerrjax paper: `--out` must be a folder")


def test_design_checks_its_file_before_out(tmp_path, nothing_computed):
    # a malformed file is reported (not the folder), and no folder is left behind
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    _fails(["design", str(bad), "--out", str(tmp_path / "new")], r"`FILE` must be valid JSON")
    assert not (tmp_path / "new").exists()


def test_grasp_does_not_use_out(tmp_path, nothing_computed):
    bad = tmp_path / "bad.json"
    bad.write_text("[]")
    _fails(["grasp", str(bad), "--out", str(tmp_path / "new")], r"`FILE` must be a table")
    assert not (tmp_path / "new").exists()


# ---------------------------------------------------------------- files (grasp and design)


def _deep_json(n: int) -> str:
    return '{"contacts": ' + "[" * n + "]" * n + "}"


FILE_CASES = {
    # name: (suffix, content as bytes or a callable of the folder, pattern of the message)
    "missing": (".json", None, r"`FILE` must be an existing JSON file, got '.*missing"),
    "invalid UTF-8": (".json", b'{"mu": "\xff\xfe"}', r"`FILE` must be a readable UTF-8 JSON"),
    "invalid JSON": (".json", b'{"mu": 0.5,', r"`FILE` must be valid JSON \(Expecting"),
    "invalid TOML": (".toml", b"mu = 0.5\n[[contacts]\n", r"`FILE` must be valid TOML \(Expected"),
    "empty": (".json", b"", r"`FILE` must be a non-empty JSON file, got .*, which is empty"),
    "blank TOML": (".toml", b"  \n\n", r"`FILE` must be a non-empty TOML file"),
    "top-level list": (".json", b"[1, 2]", r"`FILE` must be a table/object .*, got a list"),
    "repeated key": (".json", b'{"mu": 1, "mu": 2}', r"`FILE` must be JSON without a repeated"),
    "over 1 MiB": (
        ".json",
        b'{"pad": "' + b"x" * (1 << 20) + b'"}',
        r"`FILE` must be at most 1,048,576 bytes \(1 MiB\) long, got .* of 1,048,587 bytes",
    ),
    "10^6 contacts": (  # 17 MB: the size limit answers before anything is parsed
        ".json",
        ('{"contacts": [' + ", ".join(['{"position": [0, 0, 0]}'] * 10**6) + "]}").encode(),
        r"`FILE` must be at most 1,048,576 bytes",
    ),
    "deep JSON lists": (".json", _deep_json(100_000).encode(), r"`FILE` must be nested at most 16"),
    "deep JSON tables": (
        ".json",
        ('{"a": ' * 200 + "1" + "}" * 200).encode(),
        r"`FILE` must be nested at most 16 levels deep",
    ),
    "JSON nested 17 levels": (".json", _deep_json(16).encode(), r"`FILE` must be nested at most"),
    "JSON nested 16 levels": (  # the limit itself: read, then rejected for its content
        ".json",
        _deep_json(15).encode(),
        r"`(contacts\[0\]|object)` must be a table",
    ),
    "deep TOML arrays": (
        ".toml",
        ("a = " + "[" * 100_000 + "]" * 100_000).encode(),
        r"`FILE` must be nested at most 16",
    ),
    "deep TOML inline tables": (
        ".toml",
        ("a = " + "{b = " * 50_000 + "1" + "}" * 50_000).encode(),
        r"`FILE` must be nested at most 16",
    ),
    "deep TOML dotted key": (  # tomllib alone would take minutes (quadratic in the parts)
        ".toml",
        ("a" + ".a" * 100_000 + " = 1").encode(),
        r"`FILE` must be nested at most 16",
    ),
    "deep TOML header": (
        ".toml",
        ("[a" + '."a"' * 100_000 + "]\n").encode(),
        r"`FILE` must be nested at most 16",
    ),
    "JSON integer of 5000 digits": (
        ".json",
        ('{"mu": 1' + "0" * 5000 + "}").encode(),
        r"`mu` must be an integer from -2\*\*63 to 2\*\*63 - 1 .*, got an integer of 5001 digits",
    ),
    "TOML integer of 5000 digits": (
        ".toml",
        ("mu = 1" + "0" * 5000).encode(),
        r"`FILE` must be valid TOML \(an integer has more than 4300 digits\)",
    ),
    "TOML integer beyond 64 bits": (
        ".toml",
        b"mu = 100000000000000000000000\n",
        r"`mu` must be an integer from -2\*\*63 to 2\*\*63 - 1",
    ),
}


@pytest.mark.parametrize("cmd", ["grasp", "design"])
@pytest.mark.parametrize("case", list(FILE_CASES))
def test_bad_file(tmp_path, nothing_computed, cmd, case):
    suffix, content, pattern = FILE_CASES[case]
    path = tmp_path / ("missing" + suffix if content is None else "bad" + suffix)
    if content is not None:
        path.write_bytes(content)
    err = _fails([cmd, str(path), "--out", str(tmp_path / "out")], rf"^kerrjax {cmd}: ", pattern)
    assert len(err) < 400, err  # a short line, even for a huge file


@pytest.mark.parametrize("cmd", ["grasp", "design"])
def test_folder_as_file(tmp_path, nothing_computed, cmd):
    _fails([cmd, str(tmp_path)], r"`FILE` must be a JSON file, not a folder")


@pytest.mark.skipif(not pathlib.Path("/dev/zero").exists(), reason="no /dev/zero")
def test_endless_file(nothing_computed):
    _fails(["grasp", "/dev/zero"], r"`FILE` must be at most 1,048,576 bytes .*, which is longer")


def test_byte_order_mark_is_read(tmp_path, nothing_computed):
    # a UTF-8 BOM (Windows editors) is skipped: the file is read, so the next error is its own
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps({**GRASP, "mu": "0.5"}).encode())
    _fails(["grasp", str(path)], r"`mu` must be a number")


# ----------------------------------------------------------------------------- grasp files


def _grasp_mutations():
    def contact(i, **kw):
        return lambda g: g["contacts"][i].update(kw)

    def top(**kw):
        return lambda g: g.update(kw)

    many = [{"position": [0, 0, i], "frame": FRAME} for i in range(1001)]
    return {
        "unknown key in a contact": (
            contact(0, radius=1),
            r"`contacts\[0\].radius` must be one of",
        ),
        "number as a string": (top(mu="0.5"), r"`mu` must be a number or a list of 2 numbers"),
        "string in a position": (contact(1, position=[0, "1", 0]), r"`contacts\[1\].position`"),
        "string in a frame": (contact(0, frame=[[1, 0, 0], [0, 1, 0], [0, 0, "1"]]), r"\.frame`"),
        "boolean in F": (top(F=[0, 1, True, 0, 0, 0]), r"`F` must be a list of 6 numbers"),
        "string in a list": (top(mu_t=[0.5, "0.5"]), r"`mu_t` must be a number or a list"),
        "nested list": (top(mu=[[0.25, 0.25]]), r"`mu` must be a number or a list of 2"),
        "NaN": (top(F=[0, float("nan"), 0, 0, 0, 0]), r"`F` must be .* with finite entries"),
        "contact not a table": (lambda g: g["contacts"].append(3), r"`contacts\[2\]` must be a"),
        "frame and normal": (contact(0, normal=[0, 0, 1]), r"`contacts\[0\].normal` must be left"),
        "1001 contacts": (top(contacts=many), r"`contacts` must be .* at most 1,000 .*of 1,001"),
        "facets too many": (top(facets=10**6), r"`facets` must be an integer from 3 to 1,000 "),
        "unknown top-level key": (top(normal_maximum=1), r"`normal_maximum` must be one of"),
        "key with a newline": (top(**{"m\nu": 1}), r"`m\\nu` must be one of the known keys"),
        "contacts missing": (lambda g: g.pop("contacts"), r"`contacts` must be .* \(missing\)"),
    }


@pytest.mark.parametrize("case", list(_grasp_mutations()))
def test_malformed_grasp(tmp_path, nothing_computed, case):
    mutate, pattern = _grasp_mutations()[case]
    g = json.loads(json.dumps(GRASP))
    mutate(g)
    path = tmp_path / "g.json"
    path.write_text(json.dumps(g))
    _fails(["grasp", str(path)], r"^kerrjax grasp: .*g\.json: ", pattern)


def test_malformed_grasp_toml(tmp_path, nothing_computed):
    path = tmp_path / "g.toml"
    base = (
        "mu = 0.25\nF = [0, 1, 1, 0, 0, 0]\n"
        "[[contacts]]\nposition = [0, 0, 0]\nnormal = [0, 0, 1]\n"
    )
    path.write_text(base + "radius = 2\n")
    _fails(["grasp", str(path)], r"`contacts\[0\].radius` must be one of the known keys")
    path.write_text(base.replace("mu = 0.25", 'mu = "0.25"'))
    _fails(["grasp", str(path)], r"`mu` must be a number or a list of 1 numbers, got '0.25'")
    path.write_text(base.replace("[0, 0, 1]", "[0, 0, true]"))
    _fails(["grasp", str(path)], r"`contacts\[0\].normal` must be a list of 3 numbers")


# ---------------------------------------------------------------------------- design files


def _design_mutations():
    def sub(table, **kw):
        return lambda g: g[table].update(kw)

    return {
        "contacts.count 10^9": (sub("contacts", count=10**9), r"`contacts.count` must be an "),
        "contacts.count as a string": (sub("contacts", count="3"), r"`contacts.count` must be"),
        "facets too many": (sub("contacts", facets=10**6), r"`contacts.facets` must be .* 1,000 "),
        "1001 tasks": (
            lambda g: g.update(tasks=[{"wrench": [0, 0, -1, 0, 0, 0]}] * 1001),
            r"`tasks` must be a non-empty list of at most 1,000 tables .*, got a list of 1,001",
        ),
        "starts too many": (sub("optimizer", starts=10**6), r"`optimizer.starts` must be .*10,000"),
        "steps too many": (sub("optimizer", steps=10**7), r"`optimizer.steps` must be .*1,000,000"),
        "seed beyond 64 bits": (sub("optimizer", seed=2**64), r"`optimizer.seed` must be an integ"),
        "unknown key in a task": (
            lambda g: g["tasks"][0].update(torque=1),
            r"`tasks\[0\].torque` must be one of",
        ),
        "unknown key in the object": (sub("object", colour="red"), r"`object.colour` must be one"),
        "number as a string": (sub("contacts", mu="0.5"), r"`contacts.mu` must be a number"),
        "string in a wrench": (
            lambda g: g["tasks"][0].update(wrench=[0, 0, "-1", 0, 0, 0]),
            r"`tasks\[0\].wrench` must be a list of 6 numbers",
        ),
    }


@pytest.mark.parametrize("case", list(_design_mutations()))
def test_malformed_design(tmp_path, nothing_computed, case):
    mutate, pattern = _design_mutations()[case]
    g = _design()
    mutate(g)
    path = tmp_path / "d.json"
    path.write_text(json.dumps(g))
    _fails(["design", str(path), "--out", str(tmp_path / "out")], r"^kerrjax design: ", pattern)
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ usage errors


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["grasp"], r"^kerrjax grasp: the following arguments are required: file \(see `kerrjax"),
        (["design"], r"^kerrjax design: the following arguments are required: file"),
        (["frob"], r"^kerrjax: argument cmd: invalid choice: 'frob'"),
        (["roll", "--bogus"], r"^kerrjax: unrecognized arguments: --bogus \(see `kerrjax --help"),
        (["roll", "--out"], r"^kerrjax roll: argument --out: expected one argument"),
    ],
)
def test_usage_errors(nothing_computed, argv, pattern):
    _fails(argv, pattern)


# ------------------------------------------------------------------------------ safety net


def _boom(exc):
    def raise_(*args, **kwargs):
        raise exc

    return raise_


def _valid_grasp(tmp_path) -> str:
    path = tmp_path / "g.json"
    path.write_text(json.dumps({**GRASP, "contacts": GRASP["contacts"][:1]}))
    return str(path)


def test_internal_error_is_one_line(tmp_path, monkeypatch):
    monkeypatch.delenv("KERRJAX_DEBUG", raising=False)
    monkeypatch.setattr(kj, "grasp_matrix", _boom(RuntimeError("boom\n  on a second line")))
    err = _fails(["grasp", _valid_grasp(tmp_path)], rc=1)
    assert err == (
        "kerrjax grasp: internal error: RuntimeError: boom on a second line "
        "(rerun with KERRJAX_DEBUG=1 for the traceback)\n"
    )


def test_debug_shows_the_traceback(tmp_path, monkeypatch):
    monkeypatch.setenv("KERRJAX_DEBUG", "1")
    monkeypatch.setattr(kj, "grasp_matrix", _boom(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        _run(["grasp", _valid_grasp(tmp_path)])
    monkeypatch.setenv("KERRJAX_DEBUG", "0")  # "0" is off
    _fails(["grasp", _valid_grasp(tmp_path)], r"internal error: RuntimeError: boom", rc=1)


@pytest.mark.parametrize(
    "exc, rc, expected",
    [
        (
            OSError(28, "No space left on device", "out/a.png"),
            1,
            "out/a.png: No space left on device",
        ),
        (OSError(28, "No space left on device"), 1, "No space left on device"),  # stdout
        (MemoryError(), 1, "out of memory (MemoryError)"),
        (KeyboardInterrupt(), 130, "interrupted"),
    ],
    ids=["OSError", "OSError without a file", "MemoryError", "KeyboardInterrupt"],
)
def test_expected_failures_while_running(tmp_path, monkeypatch, exc, rc, expected):
    monkeypatch.delenv("KERRJAX_DEBUG", raising=False)
    monkeypatch.setattr(CLI, "_section", _boom(exc))
    err = _fails(["roll", "--out", str(tmp_path)], rc=rc)
    assert err == f"kerrjax roll: {expected}\n"


# ------------------------------------------------------------------- the installed command


@pytest.mark.parametrize("case", ["deep file", "out under a file"])
def test_from_the_console(tmp_path, case):
    # a fresh interpreter (its own recursion limit and stack): one line, no traceback
    script = pathlib.Path(sys.executable).with_name("kerrjax")
    if not script.exists():
        pytest.skip("the `kerrjax` entry point is not installed beside this interpreter")
    if case == "deep file":
        path = tmp_path / "deep.json"
        path.write_text(_deep_json(100_000))
        argv, expected = ["grasp", str(path)], "`FILE` must be nested at most 16 levels deep"
    else:
        (tmp_path / "file.txt").write_text("x")
        argv, expected = ["roll", "--out", str(tmp_path / "file.txt" / "sub")], "can be created"
    p = subprocess.run([str(script), *argv], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == "", (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert expected in p.stderr


def test_progress_option_values():
    from kerrjax._cli.main import _parse

    assert _parse([]).progress == "auto"
    assert _parse(["--progress", "off", "roll"]).progress == "off"
    assert _parse(["roll", "--progress", "on"]).progress == "on"
    assert _parse(["--progress", "off", "roll", "--progress", "on"]).progress == "on"
    with contextlib.redirect_stderr(io.StringIO()) as err:
        assert main(["roll", "--progress", "maybe"]) == 2
    assert "--progress" in err.getvalue() and err.getvalue().count("\n") == 1

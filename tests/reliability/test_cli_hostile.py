"""Every command of ``aislesight`` that reads a file, given a missing, empty, truncated, binary
or wrong-format one: exit status 2, one line on stderr naming the file (and the line, where the
format has lines), and no output written, not even in part. The services' commands run as
real processes, the others in this one (as fast, under the same ``main``)."""

from __future__ import annotations

import contextlib
import io
import json
import random
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from services.cli.main import main
from services.cli.output import write_atomically
from tests.integration.support import LAYOUT, ROOT, TRAJECTORY, child_env, free_port

KINDS = ("missing", "empty", "truncated", "binary", "wrong_format")
MAP = "type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n"
GOALS = "id,x_m,y_m\nn,1.5,2.5\ns,2.5,0.5\n"
ROS_YAML = (
    "image: map.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\n"
    "occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n"
)


def bad_file(folder: Path, kind: str, good: str, suffix: str, other: str) -> Path:
    """A file of ``kind`` standing in for one whose good content is ``good``."""
    path = folder / f"{kind}{suffix}"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_text(good[: len(good) * 2 // 5])
    elif kind == "binary":
        data = random.Random(kind + suffix).randbytes(3000)
        path.write_bytes(good.encode()[:40] + b"\n\xff\xfe\x00" + data)
    elif kind == "wrong_format":
        path.write_text(other)
    return path


def run(*args: str, timeout_s: float = 60) -> subprocess.CompletedProcess[str]:
    """The command as a process; one that has not exited after ``timeout_s`` (it went on
    to serve) is killed and reported with status ``None``."""
    argv = [sys.executable, "-m", "services.cli", *args]
    try:
        return subprocess.run(
            argv, cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else ""
        return subprocess.CompletedProcess(argv, None, "", err)  # type: ignore[arg-type]


def run_here(argv: list[str]) -> subprocess.CompletedProcess[str]:
    """The command run in this process (``aislesight``'s ``main``), stderr captured."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return subprocess.CompletedProcess(argv, code, "", err.getvalue())


IN_PROCESS = {
    "replay --layout", "replay --trajectory", "layout import MAP", "layout import --goals",
    "layout import map.yaml", "policy build",
}  # fmt: skip
"""Commands that never serve, run in this process (the others start a process each: they
would go on serving if they accepted the file)."""


def commands(folder: Path) -> dict[str, tuple[str, object]]:
    """``name -> (good content, argv maker)`` of every command that reads a file; the maker
    takes the file standing in for the good one."""
    layout, trajectory = LAYOUT.read_text(), TRAJECTORY.read_text()
    out = folder / "out"
    router = f"tcp/127.0.0.1:{free_port()}"
    (folder / "map.map").write_text(MAP)
    (folder / "goals.csv").write_text(GOALS)
    return {
        "replay --layout": (layout, lambda f: ["replay", "--layout", f, "--trajectory",
                                               str(TRAJECTORY), "--plot", str(out / "r.png")]),
        "replay --trajectory": (trajectory, lambda f: ["replay", "--layout", str(LAYOUT),
                                                        "--trajectory", f]),
        "layout import MAP": (MAP, lambda f: ["layout", "import", f, "--goals",
                                              str(folder / "goals.csv"), "-o",
                                              str(out / "l.json")]),
        "layout import --goals": (GOALS, lambda f: ["layout", "import", str(folder / "map.map"),
                                                     "--goals", f, "-o", str(out / "l.json")]),
        "layout import map.yaml": (ROS_YAML, lambda f: ["layout", "import", f, "--goals",
                                                        str(folder / "goals.csv"),
                                                        "--cell-size", "0.5", "-o",
                                                        str(out / "l.json")]),
        "policy build": (layout, lambda f: ["policy", "build", f, "--cache-dir", str(out / "c"),
                                            "--no-progress"]),
        "simulate --layout": (layout, lambda f: ["simulate", "--layout", f, "--zenoh-connect",
                                                 router]),
        "up --layout": (layout, lambda f: ["up", "--layout", f, "--no-demo", "--no-gateway",
                                           "--zenoh-listen", router, "--cache-dir",
                                           str(out / "u")]),
        "policy-cache --layout": (layout, lambda f: ["policy-cache", "--layout", f,
                                                     "--zenoh-connect", router]),
        "gateway --config": ('{"history": 8}', lambda f: ["gateway", "--config", f,
                                                         "--zenoh-connect", router]),
        "gateway --api-keys-file": ("write k1\nread k2\n", lambda f: [
            "gateway", "--api-keys-file", f, "--zenoh-connect", router]),
        "router --zenoh-config": ('{"mode": "router"}', lambda f: [
            "router", "--zenoh-config", f, "--zenoh-listen", router]),
    }  # fmt: skip


SUFFIX = {
    "replay --layout": (".json", "t_s,x_m,y_m\n0,1,1\n"),
    "replay --trajectory": (".csv", '{"t_s": 1}'),
    "layout import MAP": (".map", "id,x_m,y_m\n"),
    "layout import --goals": (".csv", '{"goals": []}'),
    "layout import map.yaml": (".yaml", MAP),
    "policy build": (".json", "type octile\n"),
    "simulate --layout": (".json", "[1, 2]"),
    "up --layout": (".json", '{"grid": 3}'),
    "policy-cache --layout": (".json", "<layout/>"),
    "gateway --config": (".json", "[1]"),
    "gateway --api-keys-file": ("", '{"write": "k1"}'),
    "router --zenoh-config": (".json5", "mode = router"),
}
"""Each file's suffix and a file of another format standing in for it."""

LINED = {
    "replay --layout", "replay --trajectory", "policy build", "simulate --layout",
    "up --layout", "policy-cache --layout", "gateway --config", "layout import MAP",
    "layout import --goals", "layout import map.yaml",
}  # fmt: skip
"""Commands whose loader names the line of a truncated or binary file."""


def named_line(path: Path, message: str) -> bool:
    """True when ``message`` names a line of ``path``: ``PATH:LINE``, or ``PATH: ...`` with
    ``line N`` in the reason (the JSON decoder's own words)."""
    path_line = re.escape(str(path)) + r":\d+"
    return re.search(path_line, message) is not None or (
        str(path) in message and re.search(r"\bline \d+", message) is not None
    )


def test_every_command_refuses_every_bad_file_in_one_line(tmp_path: Path) -> None:
    cmds = commands(tmp_path)
    assert set(cmds) == set(SUFFIX)
    cases = []
    for name, (good, make) in cmds.items():
        suffix, other = SUFFIX[name]
        folder = tmp_path / name.replace(" ", "_")
        folder.mkdir()
        for kind in KINDS:
            path = bad_file(folder, kind, good, suffix, other)
            cases.append((name, kind, path, make(str(path))))  # type: ignore[operator]
    served = [c for c in cases if c[0] not in IN_PROCESS]
    with ThreadPoolExecutor(2) as pool:
        done = dict(zip(map(id, served), pool.map(lambda c: run(*c[3]), served), strict=True))
    results = [done[id(c)] if id(c) in done else run_here(c[3]) for c in cases]
    failures = []
    for (name, kind, path, _), res in zip(cases, results, strict=True):
        lines = res.stderr.strip().splitlines()
        problem = None
        if res.returncode != 2:
            problem = f"exit {res.returncode}"
        elif len(lines) != 1:
            problem = f"{len(lines)} lines"
        elif str(path) not in lines[0]:
            problem = "the file is not named"
        elif kind in ("truncated", "binary") and name in LINED and not named_line(path, lines[0]):
            problem = "the line is not named"
        if problem:
            failures.append(f"{name} ({kind}): {problem}: {res.stderr[-600:]!r}")
    assert not failures, "\n".join(failures)
    out = tmp_path / "out"
    assert not out.exists() or not any(out.rglob("*")), list(out.rglob("*"))


def test_a_layout_is_written_whole_or_not_at_all(tmp_path: Path) -> None:
    target = tmp_path / "l.json"
    target.write_text("the previous layout")

    def half_then_fail(tmp: Path) -> None:
        tmp.write_text('{"name": "half')
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        write_atomically(target, half_then_fail)
    assert target.read_text() == "the previous layout"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.json"]

    res = run("layout", "generate", "--blocks", "2", "2", "--border", "1", "1", "--goals",
              "2", "-o", str(target))  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert json.loads(target.read_text())["goals"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.json"]


def test_an_unwritable_output_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    (tmp_path / "map.map").write_text(MAP)
    (tmp_path / "goals.csv").write_text(GOALS)
    out = tmp_path / "no-such-dir" / "l.json"
    res = run("layout", "import", str(tmp_path / "map.map"), "--goals",
              str(tmp_path / "goals.csv"), "-o", str(out))  # fmt: skip
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert str(out) in res.stderr and not out.parent.exists()


ZENOH_CONFIG_COMMANDS = ("tracker", "policy-cache", "simulate", "gateway", "router")
"""Every command that takes ``--zenoh-config``."""


def test_a_bad_zenoh_config_is_one_line_naming_the_file_and_line(tmp_path: Path) -> None:
    router = f"tcp/127.0.0.1:{free_port()}"
    files = {
        "missing": tmp_path / "missing.json5",
        "truncated": tmp_path / "truncated.json5",
        "wrong_type": tmp_path / "wrong.json5",
        "binary": tmp_path / "binary.json5",
    }
    files["truncated"].write_text('{\n  "mode": "client",\n  "connect": {"endpoints": [\n')
    files["wrong_type"].write_text('{\n  "mode": 3\n}\n')
    files["binary"].write_bytes(b"\xff\xfe\x00" + random.Random(7).randbytes(500))
    cases = [(cmd, kind, path) for cmd in ZENOH_CONFIG_COMMANDS for kind, path in files.items()]

    def argv(cmd: str, path: Path) -> list[str]:
        where = "--zenoh-listen" if cmd == "router" else "--zenoh-connect"
        return [cmd, "--zenoh-config", str(path), where, router]

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda c: run(*argv(c[0], c[2]), timeout_s=30), cases))
    failures = []
    for (cmd, kind, path), res in zip(cases, results, strict=True):
        lines = res.stderr.strip().splitlines()
        if res.returncode != 2 or len(lines) != 1 or str(path) not in lines[0]:
            failures.append(f"{cmd} ({kind}): exit {res.returncode}: {res.stderr[-600:]!r}")
        elif kind in ("truncated", "wrong_type") and not named_line(path, lines[0]):
            failures.append(f"{cmd} ({kind}): the line is not named: {lines[0]!r}")
        elif ".rs:" in lines[0]:
            failures.append(f"{cmd} ({kind}): zenoh's source location shown: {lines[0]!r}")
    assert not failures, "\n".join(failures)


def test_a_flag_value_out_of_range_is_one_line_without_the_usage() -> None:
    res = run("tracker", "--lease-ms", "100", timeout_s=30)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "python -m services.tracker: error: --lease-ms must be >= 500"
    ]


def test_a_plot_goes_into_missing_directories_whole_or_not_at_all(tmp_path: Path) -> None:
    plot = tmp_path / "no" / "such" / "run.png"
    res = run_here(["replay", "--layout", str(LAYOUT), "--trajectory", str(TRAJECTORY),
                    "--plot", str(plot)])  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert plot.read_bytes().startswith(b"\x89PNG")
    assert [p.name for p in plot.parent.iterdir()] == ["run.png"]  # no temporary left

    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    res = run_here(["replay", "--layout", str(LAYOUT), "--trajectory", str(TRAJECTORY),
                    "--plot", str(blocker / "run.png")])  # fmt: skip
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert str(blocker / "run.png") in lines[0] and "cannot write the plot" in lines[0]
    assert blocker.read_text() == "not a directory"

"""``aislesight policy build`` as a real process: a miss builds, a hit loads without numba."""

import subprocess
import sys
from pathlib import Path

from shared.core.layout import Goal, Layout, parse_grid
from shared.layout_file import save_layout

ROWS = ["........", ".##..##.", "........", ".##..##.", "........"]

# Runs the command line in a fresh interpreter, then says which heavy modules it imported.
PROBE = """
import sys
from services.cli.main import main
code = main(sys.argv[1:])
print("imported", *sorted(m for m in ("numba", "shared.fast.kernels") if m in sys.modules))
raise SystemExit(code)
"""


def policy_build(layout: Path, cache: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    args = ["policy", "build", str(layout), "--cache-dir", str(cache), "--no-progress", *extra]
    return subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_a_cache_hit_never_imports_the_compiled_build(tmp_path: Path) -> None:
    lay = Layout("cli", parse_grid(ROWS), (Goal("north", (3, 4)), Goal("south", (7, 0))))
    layout = tmp_path / "layout.json"
    save_layout(lay, layout)
    miss = policy_build(layout, tmp_path / "cache")
    assert miss.returncode == 0, miss.stderr
    assert "(built)" in miss.stdout
    assert "imported numba shared.fast.kernels" in miss.stdout  # the miss compiles the tables
    hit = policy_build(layout, tmp_path / "cache")
    assert hit.returncode == 0, hit.stderr
    assert "(loaded from cache)" in hit.stdout
    assert hit.stdout.splitlines()[-1] == "imported"
    key = [x for x in miss.stdout.splitlines() if x.startswith("key")]
    assert key and key == [x for x in hit.stdout.splitlines() if x.startswith("key")]


def test_goal_shards_in_processes_write_the_one_process_file(tmp_path: Path) -> None:
    goals = (Goal("north", (3, 4)), Goal("south", (7, 0)), Goal("west", (0, 2)))
    layout = tmp_path / "layout.json"
    save_layout(Layout("cli", parse_grid(ROWS), goals), layout)
    one = policy_build(layout, tmp_path / "one")
    two = policy_build(layout, tmp_path / "two", "--build-processes", "2")
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    assert "(built)" in two.stdout
    files = [next((tmp_path / d).glob("*.aislpol")).read_bytes() for d in ("one", "two")]
    assert files[0] == files[1]
    bad = policy_build(layout, tmp_path / "bad", "--build-processes", "0")
    assert bad.returncode == 2 and "--build-processes must be at least 1" in bad.stderr

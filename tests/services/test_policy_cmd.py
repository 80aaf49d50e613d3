import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def build(cache: Path, layout: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "policy",
            "build",
            str(layout),
            "--cache-dir",
            str(cache),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_build_then_load_from_cache(tmp_path: Path) -> None:
    layout = ROOT / "examples" / "paper" / "layout.json"
    first = build(tmp_path, layout)
    assert first.returncode == 0, first.stderr
    fields = dict(line.split(None, 1) for line in first.stdout.splitlines())
    assert fields["states"] == "640" and fields["goals"] == "3"
    assert "(built)" in fields["seconds"]
    assert int(fields["bytes"]) == Path(fields["file"]).stat().st_size
    second = build(tmp_path, layout)
    assert "(loaded from cache)" in second.stdout
    corrupt = Path(fields["file"])
    corrupt.write_bytes(corrupt.read_bytes()[:-4] + b"oops")
    third = build(tmp_path, layout)
    assert third.returncode == 0 and "(built)" in third.stdout
    assert "rebuilt" in third.stderr and "checksum mismatch" in third.stderr


def test_bad_layout_exits_2(tmp_path: Path) -> None:
    res = build(tmp_path, tmp_path / "missing.json")
    assert res.returncode == 2 and "missing.json: cannot read layout file" in res.stderr

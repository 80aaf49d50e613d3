"""The policy cache's build settings."""

import pytest

from services.policy_cache.settings import load_settings


def test_build_processes_default_flag_and_refusal(capsys: pytest.CaptureFixture[str]) -> None:
    assert load_settings([], {}).build_processes == 1
    assert load_settings(["--build-processes", "2"], {}).build_processes == 2
    with pytest.raises(SystemExit) as exc:
        load_settings(["--build-processes", "0"], {})
    assert exc.value.code == 2
    assert "--build-processes: must be at least 1, got 0" in capsys.readouterr().err

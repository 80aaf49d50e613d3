"""One-way imports: services -> shared -> shared.core; the core is numpy + standard library."""

import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def py_files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_core_uses_only_numpy_and_the_standard_library() -> None:
    allowed = set(sys.stdlib_module_names) | {"numpy", "shared"}
    for path in py_files("shared/core"):
        for name in imports_of(path):
            top = name.split(".")[0]
            assert top in allowed, f"{path.relative_to(ROOT)} imports {name}"
            if top == "shared":
                assert name.startswith("shared.core"), f"{path.relative_to(ROOT)} imports {name}"


def test_shared_never_imports_services() -> None:
    for path in py_files("shared"):
        for name in imports_of(path):
            assert not name.startswith("services"), f"{path.relative_to(ROOT)} imports {name}"


def test_core_does_no_io_or_clock_reads() -> None:
    banned = re.compile(
        r"\b(open|print|input|perf_counter|monotonic|Path)\(|\bimport (time|os|io)\b"
        r"|\bdatetime\b|^\s*import random\b"
    )
    for path in py_files("shared/core"):
        for no, line in enumerate(path.read_text().splitlines(), start=1):
            assert not banned.search(line), f"{path.relative_to(ROOT)}:{no}: {line.strip()}"


def test_no_command_imports_another_command() -> None:
    """What several commands share lives outside ``services/cli`` (``services/flags.py``,
    ``services/session.py``); ``main.py`` alone composes the commands."""
    for path in py_files("services/cli"):
        if path.name in ("main.py", "__main__.py"):
            continue
        for name in imports_of(path):
            assert not name.endswith("_cmd"), f"{path.relative_to(ROOT)} imports {name}"


def test_the_compiled_path_imports_only_the_core() -> None:
    for path in py_files("shared/fast"):
        for name in imports_of(path):
            if name.startswith("shared"):
                assert name.startswith(("shared.core", "shared.fast")), (
                    f"{path.relative_to(ROOT)} imports {name}"
                )


SERVICE_PACKAGES = ("tracker", "policy_cache", "gateway", "simulator")
SHARED_SERVICE_MODULES = (
    "services.session",
    "services.process",
    "services.flags",
    "services.drain",
)


def test_service_packages_do_not_import_each_others_internals() -> None:
    """A service package imports itself and what every service shares; the command line
    imports each package's entry point (``app`` or ``main``) only."""
    for pkg in (*SERVICE_PACKAGES, "cli"):
        for path in py_files(f"services/{pkg}"):
            for name in imports_of(path):
                if not name.startswith("services.") or name.startswith(f"services.{pkg}"):
                    continue
                _, target, *module = name.split(".")
                entry = (
                    pkg == "cli" and target in SERVICE_PACKAGES and module in (["app"], ["main"])
                )
                shared = name in SHARED_SERVICE_MODULES
                assert entry or shared, f"{path.relative_to(ROOT)} imports {name}"


def test_signal_handlers_come_from_one_place() -> None:
    """Only ``services.process.stop_on_signals`` installs signal handlers: a handler that sets
    an event itself runs on the main thread, which may hold that event's lock inside
    ``wait()``, and deadlocks there (a process that never stops on SIGTERM)."""
    for folder in ("services", "shared", "tests", "bench"):
        for path in py_files(folder):
            if path == ROOT / "services" / "process.py":
                continue
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if (
                    isinstance(node, ast.Call)
                    and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "signal"
                    and isinstance(node.func.value, ast.Name)
                    and node.func.value.id == "signal"
                ):
                    raise AssertionError(f"{path.relative_to(ROOT)}:{node.lineno} sets a handler")

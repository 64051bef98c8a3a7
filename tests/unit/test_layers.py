"""The drawing of imports has no arrow running back up (issue 19): each package imports only its
own layer and those below it, read from the source with ``ast`` (function-level imports too).

    0  app/domain                 pure numpy / numba / torch: knows nothing of HTTP, the DB or the network
    1  app/adapters, app/storage  the world outside (CMEMS, Ray sweeps) and the database
       app/settings
    2  app/services, app/schemas  use cases and the request/answer shapes they take
    3  app/api, workers           HTTP and job execution
    4  frontend                   the viewer (speaks to the API over HTTP)
    5  app/cli, app/main.py       composition roots
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
LAYERS = {
    "app/domain": 0,
    "app/adapters": 1,
    "app/storage": 1,
    "app/settings": 1,
    "app/services": 2,
    "app/schemas": 2,
    "app/api": 3,
    "workers": 3,
    "frontend": 4,
    "app/cli": 5,
    "app/main": 5,
}


def package_of(name: str) -> str | None:
    """The ``LAYERS`` key a module (dotted name or path without ``.py``) belongs to."""
    path = name.replace(".", "/")
    for key in sorted(LAYERS, key=len, reverse=True):
        if path == key or path.startswith(key + "/"):
            return key
    return None


def imported(file: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in ``file``."""
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(file.read_text(), str(file))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{alias.name}") for alias in node.names]  # from app import settings
    return found


def upward_imports() -> list[str]:
    arrows = []
    for file in sorted([*REPO.joinpath("app").rglob("*.py"), *REPO.joinpath("workers").rglob("*.py"), *REPO.joinpath("frontend").rglob("*.py")]):
        own = package_of(str(file.relative_to(REPO).with_suffix("")))
        if own is None:
            continue
        for line, module in imported(file):
            other = package_of(module)
            if other is not None and LAYERS[other] > LAYERS[own]:
                arrows.append(f"{file.relative_to(REPO)}:{line} ({own}) imports {module} ({other})")
    return arrows


def test_no_import_runs_back_up_the_layers() -> None:
    assert upward_imports() == []


def test_the_check_sees_an_upward_import(tmp_path: Path) -> None:
    """The reader finds a function-level import, so a lazy ``from workers...`` in a service would fail the test above."""
    source = tmp_path / "lazy.py"
    source.write_text("def run():\n    from workers.runner import Worker\n    import app.services.jobs\n")
    modules = [module for _, module in imported(source)]
    assert "workers.runner" in modules and "app.services.jobs" in modules
    assert package_of("workers.runner") == "workers" and LAYERS["workers"] > LAYERS["app/services"]

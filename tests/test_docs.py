"""The documentation stays true: README.md stays short, the benchmark numbers it and
docs/performance.md quote are those of the benchmarks' JSON (benchmarks/docs_numbers.py), and
every module, file and name the documents point to exists."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FILE_PATH = re.compile(r"\b(?:granflow_fem|demos|tests|benchmarks)/[\w/.-]*\w"
                       r"\.(?:py|md|json|png)\b")
FOLDER_PATH = re.compile(r"\bgranflow_fem/(?:[\w]+/)+")
DOTTED = re.compile(r"\bgranflow_fem(?:\.[A-Za-z_]\w*)+")
FROM_IMPORT = re.compile(r"^from (granflow_fem(?:\.\w+)+) import ([\w, ]+)$", re.M)
METHOD = re.compile(r"`([A-Z]\w*)\.([A-Za-z_]\w*)")          # `Class.attribute` in code spans
SOURCES = {p: p.read_text() for p in (ROOT / "granflow_fem").rglob("*.py")}


def _numbers():
    spec = importlib.util.spec_from_file_location("docs_numbers",
                                                  ROOT / "benchmarks" / "docs_numbers.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _defines(source: str, name: str) -> bool:
    """Whether a module's source defines ``name`` at any level (def, class, assignment)."""
    return re.search(rf"^\s*(?:(?:async\s+)?def|class)\s+{name}\b|^\s*{name}\s*(?::[^=\n]*)?="
                     rf"|\bself\.{name}\s*(?::[^=\n]*)?=", source, re.M) is not None


def _method(cls: str, name: str) -> str | None:
    """None if a class ``cls`` of the package defines ``name`` (in its module); else what is
    missing.  All-capital names (OUT.state.npz) are placeholders of file names."""
    if cls.isupper():
        return None
    modules = [s for s in SOURCES.values() if re.search(rf"^class {cls}\b", s, re.M)]
    if not modules:
        return f"no class {cls}"
    return None if any(_defines(s, name) for s in modules) else f"{cls} defines no {name}"


def _resolve(dotted: str) -> str | None:
    """None if ``dotted`` (granflow_fem.pkg.module.name.attr) names a package, a module, or
    names defined in a module; else what is missing."""
    parts = dotted.split(".")
    path = ROOT / parts[0]
    for i, part in enumerate(parts[1:], start=1):
        if (path / part / "__init__.py").is_file():
            path = path / part
        elif (path / f"{part}.py").is_file():
            source = (path / f"{part}.py").read_text()
            missing = [n for n in parts[i + 1:] if not _defines(source, n)]
            return f"{'.'.join(parts[:i + 1])} defines no {missing[0]}" if missing else None
        else:
            return f"no module {'.'.join(parts[:i + 1])}"
    return None


def test_readme_is_short_and_keeps_the_two_commands():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) < 15 * 1024
    assert "make demo    # creates .venv and runs the main demo" in text
    assert "make test    # creates .venv and runs the test suite" in text


def test_quoted_benchmark_numbers_are_current():
    """A benchmark rerun that changes its JSON without `python benchmarks/docs_numbers.py`
    fails here, naming the blocks that drifted."""
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "docs_numbers.py"),
                          "--check"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def test_check_reports_a_drifted_block():
    numbers = _numbers()
    data = numbers.load()
    text = (ROOT / "README.md").read_text()
    assert "<!-- numbers:auto -->" in text
    _, changed, errors = numbers.render(text, data)
    assert changed == [] and errors == []
    drifted = text.replace("| AUTO-07p | NTST", "| AUTO-07p | NTST 1", 1)
    new, changed, errors = numbers.render(drifted, data)
    assert changed == ["numbers:auto"] and errors == [] and new == text
    _, _, errors = numbers.render(text + "<!-- numbers:nothing -->\nx\n<!-- /numbers:nothing -->\n"
                                  "<!-- numbers:auto -->\n", data)
    assert len(errors) == 2


@pytest.mark.parametrize("doc", DOCUMENTS, ids=lambda p: p.name)
def test_named_files_and_modules_exist(doc):
    text = doc.read_text()
    missing = [p for p in FILE_PATH.findall(text) if not (ROOT / p).is_file()]
    missing += [p for p in FOLDER_PATH.findall(text) if not (ROOT / p).is_dir()]
    missing += [why for d in set(DOTTED.findall(text)) if (why := _resolve(d))]
    missing += [why for c, n in set(METHOD.findall(text)) if (why := _method(c, n))]
    for module, names in FROM_IMPORT.findall(text):
        missing += [why for n in names.split(",") if (why := _resolve(f"{module}.{n.strip()}"))]
    assert not missing, f"{doc.name} names what does not exist: {missing}"


def test_readme_demo_table_names_the_demos():
    text = (ROOT / "README.md").read_text()
    table = text.split("## Demos", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"^\| `(\w+\.py)` \|", table, re.M))
    assert named == {p.name for p in (ROOT / "demos").glob("*.py")}

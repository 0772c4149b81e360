"""Docstrings, comments and config comments under ``gen2sm/`` state the contract, not the history.

Every ``.py``, ``.yaml``, ``.md`` and ``.json`` file under ``gen2sm/`` (the model cards and demo files
under ``gen2sm/assets/`` excepted) is scanned line by line for

* a date ``YYYY-MM-DD`` (``20\\d\\d-\\d\\d-\\d\\d``);
* ``issue <number>`` in any case (``issue 33``, ``Issue #7``, ``issues 20``): this project's issue
  tracker is not part of the package; an upstream issue is cited as ``owner/repo#N``;
* a reference to a document outside the repository (the project's design folder and notes, the
  architecture sketch, numbered pitfalls).

A failure lists ``file:line: rule: text`` for every offending line.
"""

import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "gen2sm"
EXCEPTED = PACKAGE / "assets"
SUFFIXES = {".py", ".yaml", ".md", ".json"}

RULES: list[tuple[str, re.Pattern]] = [
    ("date", re.compile(r"20\d\d-\d\d-\d\d")),
    ("issue number", re.compile(r"\bissues?\s*#?\s*\d+", re.IGNORECASE)),
    (
        "out-of-repo document",
        re.compile(
            r"shared/design|ARCHITECTURE\.md|official-code\.md|backbones\.md|generators\.md"
            r"|environment\.md|offline-resources\.md|architecture\s+sketch|pitfalls?\s*#?\s*\d+"
            r"|design\s+notes?\b",
            re.IGNORECASE,
        ),
    ),
]


def _files(root: Path, excepted: Path) -> list[Path]:
    return sorted(
        p for p in root.rglob("*")
        if p.is_file() and p.suffix in SUFFIXES and excepted not in p.parents and "__pycache__" not in p.parts
    )


def offences(root: Path = PACKAGE, excepted: Path = EXCEPTED) -> list[str]:
    """``file:line: rule: text`` for every line under ``root`` (``excepted`` left out) that breaks a rule."""
    found = []
    for path in _files(root, excepted):
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            for rule, pattern in RULES:
                if pattern.search(line):
                    found.append(f"{path.relative_to(root.parent)}:{number}: {rule}: {line.strip()}")
    return found


def test_package_states_contracts_not_history():
    assert PACKAGE.is_dir(), PACKAGE
    found = offences()
    assert not found, "dates, issue numbers or out-of-repo documents in gen2sm/:\n" + "\n".join(found)


@pytest.mark.parametrize(
    "text",
    [
        "# the rule before 2026-12-23\n",
        '"""Fixed in issue 33."""\n',
        "x = 1  # see Issue #12\n",
        "# issues 20 and 32\n",
        "key: 3  # as in shared/design/notes.md\n",
        "# see ARCHITECTURE.md\n",
        "the architecture sketch has generate(view)\n",
        "(pitfall 7)\n",
        "# official-code.md, backbones.md, generators.md\n",
    ],
)
def test_checker_flags(tmp_path, text):
    """The scanner itself catches each kind of offence, in every scanned suffix, and skips ``assets/``."""
    pkg = tmp_path / "gen2sm"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "assets").mkdir()
    for suffix in sorted(SUFFIXES):
        (pkg / "sub" / f"f{suffix}").write_text("fine\n" + text, encoding="utf-8")
        (pkg / "assets" / f"card{suffix}").write_text(text, encoding="utf-8")
    found = offences(pkg, pkg / "assets")
    assert len(found) == len(SUFFIXES), found
    assert all(":2: " in f and "assets" not in f for f in found), found


@pytest.mark.parametrize(
    "text",
    [
        "Stability-AI/generative-models#379 (author's answer)\n",
        "ISO 8601 dates are not used; 2026 is a year\n",
        "tissue 3 is not an issue\n",
        "measured by ``benchmarks/unet_savings.py``\n",
    ],
)
def test_checker_passes(tmp_path, text):
    """An upstream ``owner/repo#N`` citation and look-alikes are not offences."""
    pkg = tmp_path / "gen2sm"
    pkg.mkdir()
    (pkg / "f.py").write_text(text, encoding="utf-8")
    assert offences(pkg, pkg / "assets") == []

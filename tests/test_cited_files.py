"""Files that the package's docstrings and comments cite exist in the repository."""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import skillplan

PACKAGE = Path(skillplan.__file__).parent
ROOT = PACKAGE.parent

CITED = re.compile(r"[\w./-]+\.(?:md|py|toml)\b")
"""A token naming a Markdown, Python or TOML file."""

OUTSIDE = ("planning-to-goal-distributions.tex", "../shared/")
"""Cited on purpose though not in the repository: the paper (cited as "the paper")."""


def _prose(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every docstring (any bare string statement) and comment."""
    out = [
        (node.lineno, node.value.value)
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Expr)
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
    ]
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    return out + [(t.start[0], t.string) for t in tokens if t.type == tokenize.COMMENT]


def _is_citation(token: str) -> bool:
    """A path (has a ``/``) or a document (``.md``); not a bare module or file name such
    as an example's ``mug.toml``, nor a placeholder such as ``data/scenes/NAME.toml``."""
    if token.startswith(OUTSIDE) or any(o in token for o in OUTSIDE):
        return False
    stem = Path(token).stem
    if stem.isupper() and not token.endswith(".md"):
        return False
    return "/" in token or token.endswith(".md")


def _missing(source: str, path: Path) -> list[str]:
    """Citations in ``source`` (the file ``path``) that resolve against none of the
    repository root, the package and the citing file's directory."""
    found = []
    for line, text in _prose(source):
        for token in CITED.findall(text):
            token = token.rstrip(".")
            if not _is_citation(token):
                continue
            if not any((base / token).exists() for base in (ROOT, PACKAGE, path.parent)):
                found.append(f"{path.relative_to(ROOT)}:{line}: {token}")
    return found


def test_every_file_a_docstring_or_comment_cites_exists():
    found = [m for path in sorted(PACKAGE.rglob("*.py")) for m in _missing(path.read_text(), path)]
    assert not found, "\n".join(found)


def test_the_check_sees_a_missing_file():
    """A missing document and path fail; the paper, placeholders and names pass."""
    source = (
        '"""Keys of DESIGN.md; see ``tests/test_cited_files.py`` and ``docs/gone.py``."""\n'
        "# the paper: ../shared/paper/planning-to-goal-distributions.tex, Sec. 5\n"
        "X = 1  # data/scenes/NAME.toml or mug.toml; ARCHITECTURE.md\n"
    )
    found = _missing(source, PACKAGE / "tasks" / "example.py")
    assert [f.split(": ", 1)[1] for f in found] == ["DESIGN.md", "docs/gone.py"]

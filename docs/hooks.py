"""MkDocs hook: the notebooks (jupytext percent-format ``notebooks/*.py``) as pages.

Each notebook becomes ``notebooks/<name>.md``: its markdown cells as text, its code
cells as Python blocks, in order (not executed here: the test suite runs them).
"""

from __future__ import annotations

from pathlib import Path

import jupytext
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent


def notebook_markdown(path: Path) -> str:
    """A jupytext notebook as markdown: text cells verbatim, code cells fenced."""
    notebook = jupytext.read(path)
    parts = []
    for cell in notebook.cells:
        source = cell.source.strip("\n")
        if not source:
            continue
        parts.append(source if cell.cell_type == "markdown" else f"```python\n{source}\n```")
    name = path.relative_to(ROOT).as_posix()
    return "\n\n".join(parts) + f"\n\n*Source: `{name}` (run it as a script or open it with " \
                                 "Jupyter and jupytext).*\n"


def on_files(files, config):
    for path in sorted((ROOT / "notebooks").glob("[0-9]*.py")):
        files.append(File.generated(config, f"notebooks/{path.stem}.md",
                                    content=notebook_markdown(path)))
    return files

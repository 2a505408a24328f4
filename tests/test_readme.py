"""The README's Python example runs as printed (the shipped replica's fit at the
defaults: about a minute, so marked slow)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_readme_has_one_python_example_that_switches_float64_on_first():
    (block,) = _python_blocks(README.read_text())
    code = [line for line in block.splitlines() if line and not line.startswith(("#", "import",
                                                                                  "from"))]
    assert code[0].startswith("gh.enable_float64()")


@pytest.mark.slow
def test_the_readme_python_example_runs(tmp_path):
    (block,) = _python_blocks(README.read_text())
    done = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True,
                          cwd=tmp_path, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    assert re.search(r"z_100 = \d+\.\d mm", done.stdout)
    assert "K_v/K_z" in done.stdout and "verdict: OK" in done.stdout

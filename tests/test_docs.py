"""The examples of docs/api.md and the README run as scripts (in a fresh interpreter, as a user would save them)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = [code for page in (ROOT / "docs" / "api.md", ROOT / "README.md")
            for code in re.findall(r"```python\n(.*?)```", page.read_text(), re.S)]  # fmt: skip


def test_there_are_examples():
    assert len(EXAMPLES) >= 7


@pytest.mark.slow  # each example starts its own interpreter (~60 s of CPU for all of them)
@pytest.mark.parametrize("k", range(len(EXAMPLES)))
def test_api_example_runs_as_a_script(k, tmp_path):
    script = tmp_path / f"example_{k}.py"
    script.write_text(EXAMPLES[k])
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip(), "an example prints what it computed"


def test_every_link_in_the_docs_resolves_inside_the_repository():
    bad = []
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if target.startswith(("http://", "https://", "mailto:")):
                continue
            path = (page.parent / target).resolve()
            if not path.exists() or ROOT.resolve() not in path.parents:
                bad.append(f"{page.relative_to(ROOT)}: {target}")
    assert not bad, "links that do not resolve inside the repository:\n" + "\n".join(bad)

"""The README's copy-me example runs as printed, from a folder holding only the files it copies."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_copy_me_example_runs_with_the_copied_files_alone(tmp_path):
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- copy-me example: start -->\n```python\n(.*?)```\n<!-- copy-me example: end -->",
                      text, re.S)
    assert block, "README.md lost its copy-me example"
    assert len(block.group(1).splitlines()) <= 36
    for name in ("discriminator.py", "motion_data.py", "data/duck.json"):   # what the guide copies, no more
        (tmp_path / name).parent.mkdir(exist_ok=True)
        shutil.copy(ROOT / name, tmp_path / name)
    (tmp_path / "example.py").write_text("import torch\ntorch.manual_seed(0)\n" + block.group(1))
    proc = subprocess.run([sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # the losses of both D's logs: the data-free style has no D and logs nothing
    assert "circle" in proc.stdout and "free" not in proc.stdout, proc.stdout
    assert proc.stdout.strip().endswith("(4, 50)")                     # K = 4 transitions of P = 50

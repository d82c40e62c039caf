"""The README's training-without-train.py example runs as printed (with a one-rollout budget)."""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_plain_sb3_example_runs(tmp_path):
    blocks = re.findall(r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(), re.S | re.M)
    code = next(b for b in blocks if "ResidualWrapper(gym.make" in b)
    assert "TIMESTEPS = 4_096" in code
    code = code.replace("TIMESTEPS = 4_096", "TIMESTEPS = 64")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr[-3000:]
    m = re.fullmatch(r"trained (\d+) steps; return on random:100000: (-?[\d.]+)", p.stdout.strip())
    assert m and int(m.group(1)) == 2048  # one rollout of 512 x 4 envs
    assert float(m.group(2)) > 0.0

"""Fixtures shared by the Python tests: one recorded reach on the mock, made once.

The recording comes from an isolated cell started by the reach bench (`hpreach-sim bench
reach --spawn`: mock-ur3 on auto ports, hp-learner and hpd on their own iceoryx2 prefix and
temp dirs, hpd in stereo mode calibrated on mock renders) that records its reach
(`--record DIR --record-all`). Binaries are those under $HP_BIN_DIR, or target/debug under
the repository root.
"""

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
BIN = Path(os.environ.get("HP_BIN_DIR", str(REPO / "target" / "debug")))
TIMEOUT_S = 900


def _bin(name):
    p = BIN / name
    if not p.exists():
        pytest.fail(f"{name} not found at {p} (build the workspace's binaries or set HP_BIN_DIR)")
    return str(p)


@pytest.fixture(scope="session")
def recording(tmp_path_factory):
    """The bench's one recorded reach: (path, bench result)."""
    root = tmp_path_factory.mktemp("recording")
    model = root / "model.safetensors"
    subprocess.run(
        [_bin("hp-learner"), "pretrain", "--samples", "4000", "--iterations", "3",
         "--epochs", "2", "--heldout", "0", "--seed", "3", "--out", str(model)],
        check=True, capture_output=True, timeout=TIMEOUT_S,
    )
    out_dir = root / "recordings"
    bench = subprocess.run(
        [_bin("hpreach-sim"), "bench", "reach", "--spawn", "--model", str(model),
         "--targets", "1", "--seed", "2", "--record", str(out_dir), "--record-all", "--json"],
        capture_output=True, text=True, timeout=TIMEOUT_S,
    )
    assert bench.returncode == 0, bench.stderr
    files = sorted(out_dir.glob("*.mcap"))
    assert len(files) == 1, (files, bench.stderr)
    assert not list(out_dir.glob("*.part")), "a temporary file was left"
    return files[0], json.loads(bench.stdout)

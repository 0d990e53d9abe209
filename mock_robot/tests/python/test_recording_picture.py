"""scripts/recording-picture.py on a reach recorded on the mock (conftest.py's `recording`):
it writes one PNG of the stated size, and refuses a file that is not a recording."""

import struct
import subprocess
import sys

from conftest import REPO

SCRIPT = REPO / "scripts" / "recording-picture.py"


def _png_size(path):
    """(width, height) from a PNG's IHDR, after checking the signature."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_the_picture_of_a_recording_has_the_stated_size(recording, tmp_path):
    path, _ = recording
    out = tmp_path / "pictures" / "reach.png"
    run = _run(path, "--out", out, "--width", "1200", "--height", "500")
    assert run.returncode == 0, run.stderr
    assert _png_size(out) == (1200, 500)
    # Decodes as a whole image (matplotlib reads it back), and is not blank.
    import matplotlib.image as mpimg

    img = mpimg.imread(out)
    assert img.shape[:2] == (500, 1200)
    assert img[..., :3].std() > 0.05, "the picture is blank"
    # Nothing temporary left beside it.
    assert sorted(p.name for p in out.parent.iterdir()) == ["reach.png"]


def test_a_file_that_is_not_a_recording_is_refused_with_the_reason(tmp_path):
    bad = tmp_path / "not.mcap"
    bad.write_bytes(b"not an mcap file")
    out = tmp_path / "x.png"
    run = _run(bad, "--out", out)
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert "not.mcap" in run.stderr and "recording" in run.stderr, run.stderr
    assert not out.exists()

"""Long work reports progress as whole lines when its output is a log, not a terminal."""

import io
import subprocess
import sys

from artprt.preview.progress import LogProgress, progress_bar
from artprt.samples.sample_character import SAMPLE_PATH


def test_a_log_gets_a_line_every_five_percent_and_one_at_the_end():
    log = io.StringIO()
    with progress_bar(1000, "bake", "frame", stream=log) as bar:
        assert isinstance(bar, LogProgress)
        for _ in range(1000):
            bar.update()
        bar.set_postfix_str("3.2 Mrays/s")
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert len(lines) == 20, lines
    assert lines[0].startswith("bake: 5 % (50/1000 frame, ")
    assert lines[-1].startswith("bake: 100 % (1000/1000 frame, ") and lines[-1].endswith(" 3.2 Mrays/s")


def test_disabled_progress_writes_nothing():
    log = io.StringIO()
    with progress_bar(10, "bake", "frame", enabled=False, stream=log) as bar:
        bar.update(10)
    assert log.getvalue() == ""


def test_a_bake_piped_to_a_log_writes_lines_not_carriage_returns(tmp_path):
    result = subprocess.run([sys.executable, "-m", "artprt", "bake", str(SAMPLE_PATH), "--clips", "wave", "--rays", "8",
                             "--no-cache", "-o", str(tmp_path / "wave.npz")], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr
    assert "\r" not in result.stderr
    progress = [line for line in result.stderr.splitlines() if line.startswith("bake: ")]
    assert 2 <= len(progress) <= 21, result.stderr
    assert progress[-1].startswith("bake: 100 % ")

"""Rendered frames to a file: ``.mp4`` (H.264), ``.gif``, ``.png`` or a folder of PNGs."""

import signal
import subprocess
import tempfile
from contextlib import ExitStack
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..format.atomic import atomic_path, naming, write_atomic
from ..format.files import WriteError
from . import PreviewError
from .pictures import png_bytes

OUTPUT_SUFFIXES = (".mp4", ".gif", ".png")  # .png: one still image; no suffix: a folder of PNGs
MAX_FPS = 240.0


def check_output(output):
    """Refuse an output that could not be written, before any work is done."""
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix and suffix not in OUTPUT_SUFFIXES:
        raise PreviewError(f"-o {output}: write .mp4, .gif, .png (a still) or a folder name without a suffix")
    if suffix and output.is_dir():
        raise PreviewError(f"-o {output}: is a folder; give a file name")
    if not suffix and output.exists() and not output.is_dir():
        raise PreviewError(f"-o {output}: is a file, not a folder")
    if not output.parent.is_dir():
        raise PreviewError(f"-o {output}: folder {output.parent} does not exist")


class FrameWriter:
    """Writes frames to ``.mp4`` (H.264), ``.gif``, ``.png`` (the first frame, a still)
    or, for any other path, a folder of ``frame_NNNN.png``. Every file is written beside
    its target and renamed when complete (``format.atomic``), so an interrupted run or a
    full disk leaves the old file as it was, and a failed write is one error naming the
    file; nothing that the command read is replaced."""

    MIN_FPS = 100 / 65535  # a frame per 655.35 s, GIF's longest delay
    MAX_GIF_FPS = 100.0  # GIF delays are whole centiseconds

    def __init__(self, output, fps):
        self.output, self.fps = Path(output), fps
        self.suffix = self.output.suffix.lower()
        self.folder = self.suffix not in OUTPUT_SUFFIXES
        self._check_rate()
        self._count, self._frames, self._encoder = 0, [], None
        self._stack = ExitStack()

    def _check_rate(self):
        """Refuse a rate the file cannot hold, before anything is written."""
        high = self.MAX_GIF_FPS if self.suffix == ".gif" else MAX_FPS
        if self.suffix in (".gif", ".mp4") and not self.MIN_FPS <= self.fps <= high:
            raise PreviewError(f"-o {self.output}: a {self.suffix} file plays {self.MIN_FPS:.4g} to {high:g} frames "
                               f"per second, not --fps {self.fps:g}")

    def __enter__(self):
        if self.folder:
            with naming(self.output):
                self.output.mkdir(parents=True, exist_ok=True)
        else:
            self._temporary = self._stack.enter_context(atomic_path(self.output))
        return self

    def write(self, image):
        if self.folder:
            write_atomic(self.output / f"frame_{self._count:04d}.png", png_bytes(image, optimize=False))
        elif self.suffix == ".mp4":
            if self._encoder is None:
                self._encoder = _Encoder(self._temporary, self.output, self.fps, image.shape)
            self._encoder.write(image)
        elif self.suffix == ".gif" or self._count == 0:
            self._frames.append(image)  # a GIF is written whole at the end, as Pillow writes one
        self._count += 1

    def __exit__(self, kind, value, traceback):
        if kind is not None:  # the temporary file goes, whatever the encoder says
            if self._encoder is not None:
                self._encoder.close(finished=False)
            return self._stack.__exit__(kind, value, traceback)
        with self._stack:
            if self._encoder is not None:
                self._encoder.close(finished=True)
            if not self.folder and not self._count:
                raise PreviewError(f"-o {self.output}: no frames to write")
            if not self.folder and self.suffix != ".mp4":
                self._save_pictures()
        return False

    def _save_pictures(self):
        from PIL import Image

        first, *rest = [Image.fromarray(frame) for frame in self._frames]
        with naming(self.output):
            if self.suffix == ".png":
                first.save(self._temporary, format="PNG")
            else:
                first.save(self._temporary, format="GIF", save_all=True, append_images=rest,
                           duration=1000.0 / self.fps, loop=0)


class _Encoder:
    """H.264 by imageio-ffmpeg's ffmpeg, run here so that its exit status is read: a
    disk that fills up makes ffmpeg fail, and the video must not count as written."""

    def __init__(self, temporary, output, fps, shape):
        from imageio_ffmpeg import get_ffmpeg_exe

        height, width = shape[:2]
        rate = Fraction(fps).limit_denominator(65535)
        self.output, self.log = output, tempfile.TemporaryFile()
        command = [get_ffmpeg_exe(), "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                   "-s", f"{width}x{height}", "-r", f"{rate.numerator}/{rate.denominator}", "-i", "-",
                   "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", "10", "-f", "mp4", str(temporary)]
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self.log)

    def write(self, image):
        try:
            self.process.stdin.write(np.ascontiguousarray(image[..., :3], dtype=np.uint8).tobytes())
        except (BrokenPipeError, OSError):
            self._failed()

    def close(self, finished):
        """Wait for ffmpeg (kill it when the frames did not all come), then check it."""
        try:
            if not finished:
                self.process.kill()
            try:
                self.process.stdin.close()
            except OSError:
                pass  # ffmpeg went away: its status says why
            code = self.process.wait()
            if finished and code != 0:
                self._failed()
        finally:
            self.log.close()

    def _failed(self):
        code = self.process.wait()
        self.log.seek(0)
        lines = self.log.read().decode("utf-8", "replace").strip().splitlines()
        reason = lines[-1][:200] if lines else (f"killed by {signal.Signals(-code).name}" if code < 0
                                                else f"exit status {code}")
        raise WriteError(self.output, f"cannot write file: ffmpeg failed ({reason})")

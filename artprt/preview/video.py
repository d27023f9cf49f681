"""Rendered frames to a file: ``.mp4`` (H.264), ``.gif``, ``.png`` or a folder of PNGs."""

import os
from pathlib import Path

from . import PreviewError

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
    or, for any other path, a folder of ``frame_NNNN.png``. A file is written beside its
    target and renamed at the end, so an interrupted run leaves the old file as it was."""

    MIN_FPS = 100 / 65535  # a frame per 655.35 s, GIF's longest delay (imageio turns MP4 rates below 5e-7 into 0)
    MAX_GIF_FPS = 100.0  # GIF delays are whole centiseconds

    def __init__(self, output, fps):
        self.output, self.fps = Path(output), fps
        self.folder = self.output.suffix.lower() not in OUTPUT_SUFFIXES
        self._check_rate()
        self._writer, self._count = None, 0
        self._temporary = self.output.with_name(f".{self.output.stem}.partial{self.output.suffix}")

    def _check_rate(self):
        """Refuse a rate the file cannot hold, before anything is written."""
        suffix = self.output.suffix.lower()
        high = self.MAX_GIF_FPS if suffix == ".gif" else MAX_FPS
        if suffix in (".gif", ".mp4") and not self.MIN_FPS <= self.fps <= high:
            raise PreviewError(f"-o {self.output}: a {suffix} file plays {self.MIN_FPS:.4g} to {high:g} frames "
                               f"per second, not --fps {self.fps:g}")

    def __enter__(self):
        if self.folder:
            self.output.mkdir(parents=True, exist_ok=True)
        return self

    def write(self, image):
        import imageio.v2 as imageio

        if self.folder:
            imageio.imwrite(self.output / f"frame_{self._count:04d}.png", image)
        elif self.output.suffix.lower() == ".png":
            if self._count == 0:
                imageio.imwrite(self._temporary, image)
        else:
            if self._writer is None:
                self._writer = self._open(imageio)
            self._writer.append_data(image)
        self._count += 1

    def _open(self, imageio):
        if self.output.suffix.lower() == ".gif":
            return imageio.get_writer(self._temporary, mode="I", duration=1000.0 / self.fps, loop=0)
        return imageio.get_writer(self._temporary, fps=self.fps, codec="libx264", quality=8,
                                  macro_block_size=2, ffmpeg_log_level="error")

    def __exit__(self, kind, value, traceback):
        try:
            if self._writer is not None:
                self._writer.close()
            if kind is None and self._count and not self.folder:
                os.replace(self._temporary, self.output)
        finally:
            if not self.folder:
                self._temporary.unlink(missing_ok=True)
        return False

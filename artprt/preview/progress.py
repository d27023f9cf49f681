"""Progress of long work, readable where it lands: a live bar on a terminal, and a line
every few percent in a log file or a pipe (CI, a build farm), where a bar's carriage-return
updates would pile up as thousands of fragments."""

import sys
import time

LOG_STEP = 0.05  # a log line every 5 % of the work


def progress_bar(total, desc, unit, enabled=True, stream=None):
    """A tqdm bar on a terminal, a :class:`LogProgress` elsewhere; both take ``update``,
    ``set_postfix_str`` and ``close``, and work as context managers."""
    stream = stream or sys.stderr
    if enabled and stream.isatty():
        from tqdm import tqdm

        return tqdm(total=total, unit=unit, desc=desc, file=stream)
    return LogProgress(total, desc, unit, stream if enabled else None)


def write_line(text, stream=None):
    """Print a line above a live bar (tqdm's ``write``) or, with none, as it is; tqdm is
    not imported for it, so a lean install can warn too."""
    stream = stream or sys.stderr
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None:
        tqdm.tqdm.write(text, file=stream)
    else:
        print(text, file=stream, flush=True)


class LogProgress:
    """Progress as whole lines: ``desc: 40 % (50/125 frame, 12.3 s) postfix``, one each
    time the work passes another :data:`LOG_STEP`, and one at the end."""

    def __init__(self, total, desc, unit, stream):
        self.total, self.desc, self.unit, self.stream = total, desc, unit, stream
        self.n, self.postfix, self.logged = 0, "", 0
        self.start = time.perf_counter()

    def update(self, n=1):
        self.n += n
        if self.total and self.n < self.total and self.n >= (self.logged + 1) * LOG_STEP * self.total:
            self.logged = int(self.n / (LOG_STEP * self.total))
            self._line()

    def set_postfix_str(self, text):
        self.postfix = text

    def close(self):
        if self.stream is not None and self.n:
            self._line()
        self.stream = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _line(self):
        if self.stream is None:
            return
        share = f"{100 * self.n / self.total:.0f} % ({self.n}/{self.total} {self.unit}, " if self.total else f"({self.n} {self.unit}, "
        tail = f" {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {share}{time.perf_counter() - self.start:.1f} s){tail}", file=self.stream, flush=True)

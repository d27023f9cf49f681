"""Stage times: each stage charged only its own seconds, re-entries added up."""

from artprt.exporter import stages
from artprt.exporter.stages import StageTimes


def test_nested_stages_are_charged_their_own_time_and_add_up(monkeypatch):
    clock = iter([0.0, 1.0, 4.0, 10.0, 10.0, 12.0])  # outer in, inner in/out, outer out, outer again
    monkeypatch.setattr(stages.time, "perf_counter", lambda: next(clock))
    times = StageTimes()
    with times("outer"):
        with times("inner"):
            pass
    with times("outer"):
        pass
    assert times.seconds == {"inner": 3.0, "outer": 9.0}  # 10 − 3, then 2 more
    assert sum(times.seconds.values()) == 12.0


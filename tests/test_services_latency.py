"""``services.latency_bench`` end to end: real source and worker processes on
ipc, a short clip, every frame's latency and its legs reported (the figures
themselves are judged in docs/benchmarks.md, not here)."""

from __future__ import annotations

import re

from services import latency_bench


def test_latency_bench_reports_every_frame_and_its_legs(capsys):
    assert latency_bench.main(["--seconds", "1.5", "--fps", "30", "--transport", "ipc"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("transport=ipc fps=30"))
    fields = dict(re.findall(r"(\w+)=([^\s]+)", line))
    assert int(fields["frames"]) == 45
    # newest-frame mode may skip a frame at start-up, never most of them
    assert int(fields["received"]) + int(fields["dropped"]) >= 44
    assert int(fields["received"]) >= 40
    p50, p99 = float(fields["p50_ms"]), float(fields["p99_ms"])
    assert 0 < p50 <= p99 < 1000
    for leg in ("track", "to_worker", "to_subscriber"):
        assert 0 <= float(fields[f"{leg}_p50_ms"]) <= float(fields[f"{leg}_p99_ms"])
    # the legs add up to the whole (medians of parts need not, but stay below p99)
    assert float(fields["track_p50_ms"]) + float(fields["to_worker_p50_ms"]) < p99 + 1
    assert "target (60 fps: p99 <= 10 ms, no drops): not measured" in out
    # the worker's CPU time per frame while tracking (start-up left out)
    assert int(fields["first_seq"]) <= 1
    assert 0 < float(fields["worker_cpu_ms"]) < 1000


def test_latency_verdict_with_init_auto_counts_drops_from_the_first_event():
    """With --init auto the frames of the start-up search publish nothing and
    count as the worker's skipped frames; the verdict judges the frames from
    the first finger event on (seq gaps and the frames after the last)."""
    r = latency_bench.Result("ipc", 60, 480, "auto", latencies=[0.005] * 470)
    r.first_seq, r.last_seq = 10, 479
    r.final_status = {"frames_skipped": 10}
    assert r.dropped == 10 and r.dropped_tracking == 0
    assert "dropped_tracking=0 PASS" in latency_bench.verdict([r])
    r.last_seq, r.latencies = 477, r.latencies[:468]  # the last two frames lost
    assert r.dropped_tracking == 2
    assert "dropped_tracking=2 FAIL" in latency_bench.verdict([r])
    truth = latency_bench.Result("ipc", 60, 480, latencies=[0.005] * 470)
    truth.first_seq, truth.last_seq, truth.final_status = 10, 479, {"frames_skipped": 10}
    assert "dropped=10 FAIL" in latency_bench.verdict([truth])

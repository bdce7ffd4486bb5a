"""The soak benchmark's short version (issue 15): ``services.soak_bench`` runs
serve, its worker and source and a subscriber, and reports every process's
RSS; and the 200 MB message probe. (The 20-minute figures are in
docs/reliability.md; the 6,000-frame history bound is in
test_reliability_clients.)"""

from __future__ import annotations

from services import soak_bench


def test_short_soak_without_clicks_reports_every_process():
    r = soak_bench.soak(minutes=0.3, clicks=False, fast=True, sample_s=1.0, n_frames=60)
    names = {p["process"] for p in r["processes"] if p.get("samples")}
    assert {"serve", "worker", "source", "subscribe"} <= names
    assert r["events"]["finger"] > 50
    assert r["events"]["click"] == 0 and r["events"]["error"] == 0
    worker = next(p for p in r["processes"] if p["process"] == "worker")
    assert worker["growth_mb"] < 20  # (the 20-minute run: see docs/reliability.md)


def test_a_200_mb_message_is_refused_before_allocation():
    r = soak_bench.oversize_probe(200)
    assert r["worker_alive"]
    assert r["worker_peak_mb"] - r["worker_resting_mb"] < 50  # was +450 MB (b42809b)

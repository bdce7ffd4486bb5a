"""TrackerParams grouped by concern, built from flat settings and back."""

import dataclasses

import pytest

from fingermouse import autoinit, track
from fingermouse.params import (
    CONFIDENT_SCORE,
    FLAT_NAMES,
    GROUPS,
    EngineParams,
    RecoveryParams,
    TrackerParams,
)


def test_groups_hold_every_setting_once_and_are_frozen():
    p = TrackerParams()
    assert set(GROUPS) == {"engine", "dynamics", "flow", "adaptation", "recovery", "likelihood"}
    for name, cls in GROUPS.items():
        assert isinstance(getattr(p, name), cls)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.engine.steps = 3  # type: ignore[misc]
    # the 44 former flat fields (plus the five cue weights) all have a flat name
    former = {
        "steps", "first_sweeps", "later_sweeps", "unconstrained_sweeps", "sigma_translation",
        "sigma_rotation", "sigma_log_scale", "sigma_shape", "velocity_damping",
        "bend_prediction", "bend_speed_deg_s", "prediction_shares", "use_flow", "flow_window",
        "flow_levels", "flow_iterations", "flow_check", "flow_margin", "carry", "fused",
        "t_max_translation", "t_max_matrix_fraction", "structured_t_max", "t_max_rotation",
        "t_max_log_scale", "t_max_shape_fraction", "potential_sigma", "roi_margin",
        "skin_adapt_rate", "skin_adapt_every", "scale_adapt_rate", "scale_lead",
        "adapt_confidence", "lost_confidence", "lost_frames", "refind_score", "refind_margin",
        "doubt_confidence", "doubt_frames", "doubt_every",
    }  # fmt: skip
    assert former <= set(FLAT_NAMES)


def test_from_flat_and_back():
    p = TrackerParams.from_flat(
        {"n_samples": 80, "seed": 4, "lost_frames": 5, "use_flow": False, "steps": 4,
         "bend_speed_deg_s": [300.0, 500.0], "w_tip": 6.0, "engine": {"carry": "mixed"}}
    )  # fmt: skip
    assert p.n_samples == 80 and p.seed == 4 and p.method == "svmap"
    assert p.recovery == RecoveryParams(lost_frames=5)
    assert p.flow.enabled is False and p.engine == EngineParams(steps=4, carry="mixed")
    assert p.dynamics.bend_speed_deg_s == (300.0, 500.0)  # lists (TOML) as tuples
    assert p.likelihood.w_tip == 6.0
    assert TrackerParams.from_flat(p.to_flat()) == p
    assert TrackerParams.from_flat({}) == TrackerParams()
    with pytest.raises(ValueError, match="unknown tracker setting 'sampels'"):
        TrackerParams.from_flat({"sampels": 3})
    with pytest.raises(ValueError, match="unknown flow settings"):
        TrackerParams.from_flat({"flow": {"flow_window": 3}})


def test_one_confident_score():
    assert autoinit.CONFIDENT_SCORE is CONFIDENT_SCORE
    assert track.AUTO_MIN_SCORE == CONFIDENT_SCORE
    assert TrackerParams().recovery.refind_score == CONFIDENT_SCORE == 0.6

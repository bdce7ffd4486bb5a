"""Gait figures and exports from joint angles: events, cadence, cycles, normative band.

Takes the per-frame angles of a synthetic walk (``walker.synth``; a capture's
``meta.json`` works the same way through ``walker.exports.figures_from_meta``),
finds heel strikes and toe offs, the strides, cadence and stance, normalises
the knee to the gait cycle, scores it against the speed-matched Schwartz 2008
band, draws the cycle figure and writes the CSV and OpenSim files.

    python docs/examples/walker_gait_figures.py
"""

import tempfile
from pathlib import Path

import numpy as np

from walker import synth
from walker.exports import read_mot, write_exports
from walker.gait_events import gait_figures
from walker.gait_plot import plot_gait_cycles

spec = synth.STANDARD_WALKER_SCENES["slow_walker"]
truth = synth.generate_truth(spec)  # the walk only, nothing rendered
angles = truth.arrays["angles"]  # (N, 12) degrees, walker.body.ANGLE_NAMES order
fig = gait_figures(angles, spec.fps, period_frames=spec.period_frames)

s = fig.summary
print(f"heel strikes (frames), near leg: {np.round(fig.events.heel_strike['near'], 1).tolist()}")
print(f"cadence {s['cadence_steps_per_min']:.1f} steps/min over {s['steps']} steps")
stride, stance = s["all"]["stride_s"], s["all"]["stance_pct"]
print(f"stride {stride['mean']:.2f} +- {stride['sd']:.2f} s, stance {stance['mean']:.1f} %")
f_star = fig.speed["dimensionless_cadence"]
print(f"speed class {fig.speed['class']} (dimensionless cadence {f_star:.2f})")
knee_mean, knee_sd = fig.curve_stats("near", "knee")
print(f"near knee at 0/25/50/75 % of the cycle: {knee_mean[[0, 25, 50, 75]].round(1).tolist()} deg")
gvs = fig.deviation["near"]["knee"]["gvs_deg"]
print(f"knee GVS {gvs:.1f} deg against the band of {fig.speed['normative_model']}")

with tempfile.TemporaryDirectory() as tmp:
    files = write_exports(tmp, angles, spec.fps, fig)
    plot_gait_cycles(fig, Path(tmp) / "gait_cycles.png")
    table = np.genfromtxt(
        files["gait_strides_csv"], delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    header, columns, data = read_mot(files["angles_mot"])
    print(
        f"gait_strides.csv: {table.size} strides; angles.mot: {header['nRows']} rows, "
        f"columns {columns[:4]}..."
    )

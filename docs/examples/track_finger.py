"""Track an index finger and turn it into mouse events, in one process.

Generates a short clip with ground truth (``fingermouse.synth``), tracks it
with the SV-MAP finger tracker from the true first-frame pose, feeds every
finger state to the gesture layer and prints the events (key down/up,
clicks, double clicks, lost/found).

    python docs/examples/track_finger.py
"""

from fingermouse import synth
from fingermouse.gestures import make_finger_mouse
from fingermouse.tracker import FingerTracker, TrackerParams

spec = synth.quick_scene("plain", n_frames=90)  # 3 s at 30 fps, 640x480
truth = synth.generate_truth(spec)
tracker = FingerTracker(TrackerParams(seed=0))
mouse = make_finger_mouse(cursor_events=False)  # gestures only, not every cursor move

for i, frame in enumerate(synth.render_frames(spec, truth)):
    if i == 0:
        pose = {k: truth[0][k] for k in ("mcp", "pip", "dip", "tip")}
        state = tracker.initialize(frame, pose, truth[0]["flex_sign"])
    else:
        state = tracker.update(frame, truth[i]["t"])
    for event in mouse.update(state):
        print(f"frame {state.frame:3d} t={state.t:5.2f}s  {event.to_json()}")

print(f"done: {spec.n_frames} frames, last key state {state.key!r}")

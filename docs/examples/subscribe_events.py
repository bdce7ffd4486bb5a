"""The service end to end: run ``fingermouse serve`` on a clip and subscribe.

Writes a short generated clip, starts the service (frame source and tracker
worker as two processes) with its events on a private ipc endpoint, and
reads the gesture events with the typed client (``services.client``)
until the worker says the stream has ended.

    python docs/examples/subscribe_events.py
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from fingermouse import synth
from services.client import Subscriber

with tempfile.TemporaryDirectory() as tmp:
    spec = synth.quick_scene("plain", n_frames=90)
    video = synth.write_scene(spec, Path(tmp))
    row0 = synth.generate_truth(spec)[0]
    init = Path(tmp) / "init.json"
    init.write_text(json.dumps({k: row0[k] for k in ("mcp", "pip", "dip", "tip", "flex_sign")}))
    events = f"ipc://{tmp}/events"
    serve = subprocess.Popen(
        [sys.executable, "-m", "fingermouse.cli", "serve", "--source", str(video),
         "--events", events, "--init", str(init), "--wait-subscriber", "20"]
    )  # fmt: skip
    try:
        with Subscriber(events, topics=["gesture", "tracking", "status"]) as sub:
            for event in sub:
                if event.type == "status":
                    if event.state == "ended":
                        break
                    continue
                print(f"{event.type:8s} {event.kind:12s} frame {event.frame}")
    finally:
        code = serve.wait(30)
print(f"done: serve exited with {code}")

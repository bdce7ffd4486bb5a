"""One spelling per setting, from the TOML file through ``serve`` to the worker
(services/serve.py, services/tracker_worker.py). No process is started."""

from __future__ import annotations

import argparse
import json
from dataclasses import fields

import pytest

from services import bus, serve
from services import tracker_worker as tw

SHARED = serve.WORKER_SETTINGS


def _worker_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    tw.add_cli_arguments(parser)
    return parser.parse_args(list(argv))


def _serve_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    serve.add_cli_arguments(parser)
    return parser


def test_serve_hands_the_worker_every_setting_they_share_with_the_same_default():
    assert set(SHARED) == {
        "init", "mode", "method", "samples", "seed", "heartbeat", "idle_timeout",
        "wait_subscriber", "curve_secret", "curve_clients", "mouse",
    }  # fmt: skip
    worker = {f.name: f for f in fields(tw.WorkerConfig)}
    for f in fields(serve.ServeConfig):
        if f.name in SHARED and f.name != "mouse":
            assert f.default == worker[f.name].default, f.name
    assert (tw.WorkerConfig.heartbeat, tw.WorkerConfig.idle_timeout) == (
        tw.HEARTBEAT_S,
        tw.IDLE_TIMEOUT_S,
    )


def test_every_setting_has_one_flag_of_its_own_name():
    parser = argparse.ArgumentParser()
    tw.add_cli_arguments(parser)
    dests = {a.dest: a.option_strings for a in parser._actions}
    for f in fields(tw.WorkerConfig):
        if f.name == "name":  # the stream id before the first frame: not a command-line setting
            continue
        assert f"--{f.name.replace('_', '-')}" in dests[f.name], f.name
    assert "--mouse-options" in dests["mouse"]  # the old spelling, kept as an alias
    dests = {a.dest: a.option_strings for a in _serve_parser()._actions}
    for f in fields(serve.ServeConfig):
        if f.name != "shutdown_timeout":  # TOML / environment only
            assert f"--{f.name.replace('_', '-')}" in dests[f.name], f.name


def test_the_worker_command_carries_one_config_that_reads_back_equal():
    cfg = serve.load_config(
        {
            "source": "clip.mp4",
            "init": "init.json",
            "mode": "lossless",
            "samples": 30,
            "heartbeat": 0.25,
            "idle_timeout": 0,
            "wait_subscriber": 3,
            "mouse": '{"hold_s": 0.6, "screen": [800, 600]}',
        },
        environ={},
    )
    worker_cmd, _ = serve.child_commands(cfg, "ipc:///tmp/e", "ipc:///tmp/f")
    assert worker_cmd[1:3] == ["-m", "services.tracker_worker"]
    assert worker_cmd.count("--config") == 1 and "--heartbeat" not in worker_cmd
    got = tw.config_from_args(_worker_args(*worker_cmd[3:]))
    assert got == serve.worker_config(cfg, "ipc:///tmp/e", "ipc:///tmp/f")
    assert (got.events, got.frames, got.mode, got.samples, got.heartbeat) == (
        "ipc:///tmp/e",
        "ipc:///tmp/f",
        "lossless",
        30,
        0.25,
    )
    assert got.idle_timeout is None  # <= 0: wait forever, as the flag always meant
    assert got.init == "init.json" and got.wait_subscriber == 3.0
    assert dict(got.mouse) == {"hold_s": 0.6, "screen": [800, 600]}


def test_worker_flags_override_its_config_and_keep_their_old_meaning(tmp_path):
    base = json.dumps({"frames": "inproc://f", "events": "inproc://e", "heartbeat": 2.0})
    cfg = tw.config_from_args(_worker_args("--config", base, "--heartbeat", "0.5"))
    assert cfg.heartbeat == 0.5 and cfg.idle_timeout == tw.IDLE_TIMEOUT_S
    cfg = tw.config_from_args(
        _worker_args("--frames", "inproc://f", "--events", "inproc://e", "--idle-timeout", "-1",
                     "--mouse-options", '{"gain": 2}', "--no-warm-up", "--keep-waiting")
    )  # fmt: skip
    assert cfg.idle_timeout is None and cfg.mouse == {"gain": 2}
    assert cfg.warm_up is False and cfg.keep_waiting is True
    assert cfg.events_hwm == bus.EVENTS_SNDHWM and cfg.mode == "newest"
    toml = tmp_path / "worker.toml"
    toml.write_text('frames = "inproc://f"\nevents = "inproc://e"\nseed = 4\n[mouse]\ngain = 3\n')
    cfg = tw.config_from_args(_worker_args("--config", str(toml)))
    assert cfg.seed == 4 and cfg.mouse == {"gain": 3}


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--frames", "inproc://f"), "events endpoints are required"),
        (("--config", '{"frames": "a", "events": "b", "heartbeet": 1}'), "unknown settings"),
        (("--config", '{"frames": "a", "events": "b", "samples": "50"}'), "bad value"),
        (("--config", '{"frames": "a", "events": "b", "heartbeat": true}'), "bad value"),
        (("--config", "{not json"), "not valid JSON"),
        (("--config", "/nonexistent/worker.json"), "--config /nonexistent"),
    ],
)
def test_unusable_worker_settings_are_a_worker_error(argv, message):
    with pytest.raises(tw.WorkerError, match=message):
        tw.config_from_args(_worker_args(*argv))


def test_a_bad_mouse_flag_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        _worker_args("--frames", "a", "--events", "b", "--mouse", "[1]")
    assert exc.value.code == 2
    assert "JSON object" in capsys.readouterr().err

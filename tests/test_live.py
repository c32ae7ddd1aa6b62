"""Live view (``--live``): a WebSocket client of either protocol name (``foxglove.sdk.v1``: Foxglove;
``foxglove.websocket.v1``: Lichtblick) receives every channel of a run over the Foxglove WebSocket
protocol; the messages are the file's CDR messages; every channel is advertised before its first
message, and a client subscribing the moment it sees an advertisement is served."""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
import pytest

from testbench.application.cli import main
from testbench.application.pipeline import LiveSink, RunHeader
from testbench.core.results import EstimateTrack, RunResult
from testbench.core.samples import Recording
from testbench.recording import channels as chn
from testbench.recording.live import SUBPROTOCOLS, LiveServer, is_loopback
from testbench.simulation.model import load_turntable

websockets_sync = pytest.importorskip("websockets.sync.client")
N = 40


def _run(start: int) -> RunResult:
    rng = np.random.default_rng(start)
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
    rec = Recording(
        time_ns=(np.arange(N, dtype=np.int64) + start) * 50_000_000,
        quaternion=ident.copy(),
        body_rate=rng.standard_normal((N, 3)),
        specific_force=rng.standard_normal((N, 3)),
        joint_angle=np.zeros((N, 2)),
        joint_rate=np.zeros((N, 2)),
        joint_reference=np.zeros((N, 2)),
        gyro=rng.standard_normal((N, 3)),
        accel=rng.standard_normal((N, 3)),
    )
    track = EstimateTrack(
        name="acf",
        filter="acf",
        gyro_source="rls",
        quaternion=ident.copy(),
        bias=np.zeros((N, 3)),
        kp=np.ones(N),
        alpha=np.zeros(N),
        motion_class=np.zeros(N, dtype=np.int8),
    )
    return RunResult(recording=rec, denoised={"rls": rec.gyro * 0.5}, estimates={"acf": track}, settings={})


@pytest.mark.parametrize("subprotocol", SUBPROTOCOLS)
def test_client_receives_every_channel(subprotocol: str) -> None:
    table = load_turntable()
    server = LiveServer(port=0, pace="fast")
    try:
        sink = LiveSink(server)
        header = RunHeader(config=None, table=table, metadata={}, attachments={}, settings={})  # type: ignore[arg-type]
        sink.begin(header)
        sink.write(_run(0))  # the channels exist (advertised) from the first chunk on
        received: dict[str, list[tuple[int, bytes]]] = {}
        with websockets_sync.connect(server.url, subprotocols=[subprotocol], open_timeout=10) as ws:
            assert ws.subprotocol == subprotocol
            info = json.loads(ws.recv(timeout=10))
            assert info["op"] == "serverInfo" and info["name"] == "testbench"
            channels: dict[int, dict[str, Any]] = {}
            subscribed: dict[int, dict[str, Any]] = {}
            for part in range(1, 200):
                while True:
                    try:
                        frame = ws.recv(timeout=0.05)
                    except TimeoutError:
                        break
                    if isinstance(frame, str):
                        op = json.loads(frame)
                        if op.get("op") == "advertise":
                            channels.update({c["id"]: c for c in op["channels"]})
                    elif frame[0] == 1:  # message data: opcode, subscription id, log time, payload
                        sub_id, t = struct.unpack_from("<IQ", frame, 1)
                        received.setdefault(subscribed[sub_id]["topic"], []).append((t, bytes(frame[13:])))
                new = [cid for cid in channels if cid not in {c["id"] for c in subscribed.values()}]
                if new:
                    subs = [{"id": 100 + cid, "channelId": cid} for cid in new]
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    subscribed.update({100 + cid: channels[cid] for cid in new})
                if channels and set(received) >= {c["topic"] for c in channels.values()}:
                    break
                sink.write(_run(part * N))
        topics = {c["topic"]: c for c in channels.values()}
        assert set(topics) == {
            *chn.RECORDING_CHANNELS,
            "/scene",
            "/gyro/rls",
            "/attitude/acf",
            "/filter/acf/state",
        }
        assert set(received) == set(topics)
        for topic, msgs in received.items():
            c = topics[topic]
            assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg")
            assert c["schema"] == chn.schema_text(c["schemaName"])
            for t, data in msgs[:3]:
                msg = chn.decode_message(c["schemaName"], data)
                if "header" in msg:
                    assert msg["header"]["stamp"]["sec"] * 10**9 + msg["header"]["stamp"]["nanosec"] == t
        sink.finish(None)
    finally:
        server.stop()


def test_simulate_live_runs_and_says_where(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim.mcap"
    args = ["simulate", "static", "--out", str(out), "--duration", "1", "--live", "--live-port", "0"]
    assert main([*args, "--live-pace", "fast"]) == 0
    assert "live: ws://127.0.0.1:" in capsys.readouterr().out and out.is_file()


def test_live_options_refuse_and_warn(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["simulate", "static", "--duration", "1", "--live", "--live-pace", "fast"]
    assert main([*base, "--out", str(tmp_path / "a.mcap"), "--live-port", "70000"]) == 2
    assert "--live-port 70000" in capsys.readouterr().err
    assert not (tmp_path / "a.mcap").exists()
    assert main([*base, "--out", str(tmp_path / "b.mcap"), "--live-port", "0", "--live-host", "0.0.0.0"]) == 0
    assert "serves the run to other machines" in capsys.readouterr().err
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("example.org")
    with pytest.raises(ValueError, match="live pace"):
        LiveServer(port=0, pace="slow")


def test_realtime_pacing_stops_when_told() -> None:
    """Ctrl-C while pacing: publish returns at once with what it logged (the pipeline then stops)."""
    stop = {"now": False}
    server = LiveServer(port=0, pace="realtime", should_stop=lambda: stop["now"])
    try:
        data = [b"\x00\x01\x00\x00" + bytes(16)] * 3
        slot = [("/gyro/x", chn.GYRO_RATE, data)]
        # the first sample is due at once; the next ones are 1000 s later on the wall clock
        stop["now"] = False
        assert server.publish([0], slot) == 1
        stop["now"] = True
        assert server.publish([1000 * 10**9, 2000 * 10**9], slot) == 0
        assert server.messages == 1
    finally:
        server.stop()
        server.stop()  # idempotent


def _poll(ws: Any, until: Any, limit: int = 2000) -> list[str | bytes]:
    """Frames received until ``until(frames)`` holds (at most ``limit`` reads of 0.05 s each)."""
    frames: list[str | bytes] = []
    for _ in range(limit):
        if until(frames):
            return frames
        try:
            frames.append(ws.recv(timeout=0.05))
        except TimeoutError:
            continue
    raise AssertionError(f"condition not met after {len(frames)} frames")


def test_every_message_follows_its_advertisement_and_an_eager_subscription_is_served() -> None:
    """The start-up race (issue 24: "Unknown channel ID: 1" for /tf): a client connected before the
    first message subscribes to each channel the moment its advertisement arrives, from another
    thread, while the run creates channels and logs their first messages back to back. Whatever
    the interleaving: no subscription is refused, every message frame's channel was advertised
    earlier in the stream, and once subscribed every channel's next message arrives."""
    import threading

    topics = [f"/gyro/d{k}" for k in range(40)]
    payload = [b"\x00\x01\x00\x00" + bytes(16)]
    server = LiveServer(port=0, pace="fast")
    try:
        with websockets_sync.connect(server.url, subprotocols=[SUBPROTOCOLS[1]], open_timeout=10) as ws:
            assert json.loads(ws.recv(timeout=10))["op"] == "serverInfo"  # before any channel exists
            stream: list[tuple[str, Any]] = []  # ("advertise", ids) / ("status", msg) / ("data", sub id)
            subs: dict[int, int] = {}  # subscription id -> channel id
            done = threading.Event()

            def client() -> None:
                while not done.is_set():
                    try:
                        frame = ws.recv(timeout=0.05)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        op = json.loads(frame)
                        if op["op"] == "advertise":
                            ids = [c["id"] for c in op["channels"]]
                            stream.append(("advertise", ids))
                            new = [{"id": 1000 + cid, "channelId": cid} for cid in ids]
                            subs.update({1000 + cid: cid for cid in ids})
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                        elif op["op"] == "status":
                            stream.append(("status", op["message"]))
                    else:
                        stream.append(("data", struct.unpack_from("<I", frame, 1)[0]))

            th = threading.Thread(target=client)
            th.start()
            try:
                for k, topic in enumerate(topics):  # channel k: created and logged at once
                    server.publish([k], [(topic, chn.GYRO_RATE, payload)])
                ids = [server.channel(topic, chn.GYRO_RATE) for topic in topics]
                # every subscription reaches the server (the status of a refusal would come first)
                for _ in range(2000):
                    clients = list(server._clients)
                    if clients and len(clients[0].subs) == len(topics):
                        break
                    th.join(timeout=0.01)
                n_before = sum(1 for kind, _ in stream if kind == "data")
                server.publish([10**9], [(topic, chn.GYRO_RATE, payload) for topic in topics])
                for _ in range(2000):
                    if sum(1 for kind, _ in stream if kind == "data") >= n_before + len(topics):
                        break
                    th.join(timeout=0.01)
            finally:
                done.set()
                th.join()
        assert [m for kind, m in stream if kind == "status"] == []
        advertised: set[int] = set()
        for kind, value in stream:
            if kind == "advertise":
                advertised.update(value)
            elif kind == "data":
                assert subs[value] in advertised  # the frame's channel was advertised before it
        assert advertised == set(ids)
        last = [subs[v] for kind, v in stream if kind == "data"][-len(topics) :]
        assert sorted(last) == sorted(ids)  # each channel's message after the subscriptions
    finally:
        server.stop()


def test_a_client_without_the_protocol_gets_400() -> None:
    from websockets.exceptions import InvalidStatus

    server = LiveServer(port=0, pace="fast")
    try:
        for offered in (None, ["foxglove.websocket.v2"]):
            with pytest.raises(InvalidStatus) as err:
                websockets_sync.connect(server.url, subprotocols=offered, open_timeout=10)  # type: ignore[arg-type]
            assert err.value.response.status_code == 400
        with websockets_sync.connect(
            server.url, subprotocols=[*reversed(SUBPROTOCOLS)], open_timeout=10
        ) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"  # both offered: the current name
    finally:
        server.stop()


def test_wire_format_matches_foxglove_sdk() -> None:
    """The same channel and message through foxglove-sdk's server and ours: the same advertisement
    (but the id) and the same message-data frame (but the subscription id)."""
    foxglove = pytest.importorskip("foxglove")
    msg = b"\x00\x01\x00\x00" + bytes(range(40))  # a CDR header and 40 bytes, carried as they are

    def capture(url: str, log: Any) -> tuple[dict[str, Any], bytes]:
        with websockets_sync.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            frames = _poll(ws, lambda f: any(isinstance(x, str) and '"advertise"' in x for x in f))
            (adv,) = [
                json.loads(x)["channels"][0] for x in frames if isinstance(x, str) and '"advertise"' in x
            ]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 5, "channelId": adv["id"]}]}))
            for _ in range(500):  # both servers enter a subscription asynchronously: log until one arrives
                log()
                try:
                    frame = ws.recv(timeout=0.02)
                except TimeoutError:
                    continue
                if isinstance(frame, bytes):
                    return adv, frame
            raise AssertionError("no message data")

    ctx = foxglove.Context()
    sdk = foxglove.start_server(name="ref", host="127.0.0.1", port=0, context=ctx)
    schema = foxglove.Schema(
        name=chn.GYRO_RATE, encoding="ros2msg", data=chn.schema_text(chn.GYRO_RATE).encode()
    )
    channel = foxglove.Channel("/gyro/x", schema=schema, message_encoding="cdr", context=ctx)
    ours = LiveServer(port=0, pace="fast")
    try:
        ref_adv, ref_frame = capture(
            f"ws://127.0.0.1:{sdk.port}", lambda: channel.log(msg, log_time=123_456_789)
        )
        ours.channel("/gyro/x", chn.GYRO_RATE)
        adv, frame = capture(
            ours.url, lambda: ours.publish([123_456_789], [("/gyro/x", chn.GYRO_RATE, [msg])])
        )
    finally:
        channel.close()
        sdk.stop()
        ours.stop()
    assert {k: v for k, v in adv.items() if k != "id"} == {k: v for k, v in ref_adv.items() if k != "id"}
    assert frame[0] == ref_frame[0] == 1
    assert struct.unpack_from("<I", frame, 1) == struct.unpack_from("<I", ref_frame, 1) == (5,)
    assert frame[5:] == ref_frame[5:]


def test_requests_it_cannot_honour_get_a_status() -> None:
    server = LiveServer(port=0, pace="fast")
    try:
        cid = server.channel("/gyro/x", chn.GYRO_RATE)
        with websockets_sync.connect(server.url, subprotocols=[SUBPROTOCOLS[1]], open_timeout=10) as ws:
            _poll(ws, lambda f: any(isinstance(x, str) and '"advertise"' in x for x in f))
            requests = [
                {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 999}]},
                {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": cid}]},
                {"op": "subscribe", "subscriptions": [{"id": 2, "channelId": cid}]},
                {"op": "getParameters", "parameterNames": []},
            ]
            for req in requests:
                ws.send(json.dumps(req))
            ws.send(b"\x01\x00\x00\x00\x00")  # client message data: no clientPublish
            frames = _poll(ws, lambda f: sum(isinstance(x, str) and '"status"' in x for x in f) >= 4)
        statuses = [json.loads(x) for x in frames if isinstance(x, str)]
        assert [(s["level"], s["message"]) for s in statuses] == [
            (2, "Unknown channel ID: 999"),
            (1, f"Client is already subscribed to channel: {cid}"),
            (1, "operation 'getParameters' is not supported by this server"),
            (2, "this server does not accept client messages (no clientPublish)"),
        ]
    finally:
        server.stop()


def test_a_full_queue_drops_the_oldest_message_frame_never_a_control_message() -> None:
    from testbench.recording.live import BACKLOG, _Client

    client = _Client(ws=None)
    client.put("advertise")
    for k in range(BACKLOG + 5):
        client.put(k.to_bytes(4, "little"))
        if k == 2:
            client.put("unadvertise")
    assert client.data == BACKLOG and client.dropped == 5
    assert list(client.queue)[:2] == ["advertise", "unadvertise"]
    frames = [int.from_bytes(x, "little") for x in client.queue if isinstance(x, bytes)]
    assert frames == list(range(5, BACKLOG + 5))

"""Live view: the channels of a run served over the Foxglove WebSocket protocol as they are produced.

:class:`LiveServer` is a WebSocket server (the ``websockets`` package, its asyncio server in a
thread of its own) speaking the Foxglove WebSocket protocol under both of its names:
``foxglove.sdk.v1`` (Foxglove, foxglove-sdk clients) and ``foxglove.websocket.v1`` (Lichtblick and
the older ``@foxglove/ws-protocol`` clients). The two are the same protocol (Foxglove renamed it
with foxglove-sdk; every foxglove-sdk release up to 0.30 accepts only the new name, so Lichtblick
got HTTP 400 from it). A client offering both gets ``foxglove.sdk.v1``; a client offering neither
gets HTTP 400, as from foxglove-sdk.

It serves the subset a viewer of recorded channels uses: ``serverInfo``, ``advertise`` /
``unadvertise``, ``subscribe`` / ``unsubscribe``, binary message data (opcode 1: subscription id,
log time, payload) and ``status`` for a request it cannot honour (an unknown channel, a reused
subscription id, an operation it does not support: publishing, parameters, services). The
messages are the very messages the MCAP file gets: the same topics, ROS 2 message definitions
(``ros2msg``) and CDR bytes (:mod:`testbench.recording.messages`), so Foxglove / Lichtblick show
them with the same layout (``experiments/foxglove-layout.json``, ``testbench layout``). Open
``ws://127.0.0.1:8765`` in Foxglove ("Open connection" -> Foxglove WebSocket) or Lichtblick.

Ordering (why not foxglove-sdk's server): every channel is advertised before its first message, and
a client that subscribes the moment it sees an advertisement is always served. The publishing
thread hands each new channel and then each block of messages to the server's event loop, which
runs them in that order: the channel table a ``subscribe`` is checked against already holds every
channel a client was told of. foxglove-sdk 0.30 sends an advertisement before it enters the channel
in the client's table (``advertise_channels`` in its ``connected_client.rs``), so on a loaded
machine a fast client's subscription could be refused ("Unknown channel ID: 1" for ``/tf``).

A slow client does not hold the run back: each client has a queue of at most :data:`BACKLOG`
message frames, the oldest dropped when it is full (control messages are never dropped), as
foxglove-sdk's ``message_backlog_size`` does.

:meth:`LiveServer.publish` logs one block of samples in log-time order, either as fast as it comes
(``pace="fast"``) or paced to simulated time (``pace="realtime"``: a sample is logged when its time,
counted from the first sample, has passed on the wall clock). A client sees what is logged after it
subscribed. The server binds to 127.0.0.1 unless told otherwise: a run's data has no access control.
"""

from __future__ import annotations

import asyncio
import collections
import ipaddress
import itertools
import json
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from testbench.recording import channels as ch
from testbench.recording import ros2_msgs

#: Default port of the Foxglove WebSocket protocol.
DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"
PACES = ("realtime", "fast")
#: The protocol's names, preferred first: foxglove-sdk's, then ws-protocol's (Lichtblick).
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
#: Message frames queued per client before the oldest is dropped (foxglove-sdk's default).
BACKLOG = 1024
#: Largest message a client may send (its requests are small JSON; publishing is not offered).
MAX_CLIENT_MESSAGE = 1 << 20
#: Messages the event loop queues for its clients before it lets their writers run: a block of a
#: fast run (thousands of messages) is delivered in such slices, so a client that keeps up loses
#: nothing to the backlog.
DISPATCH_SLICE = 256
#: Seconds :meth:`LiveServer.stop` waits for the clients' queues to drain before closing.
DRAIN_S = 2.0
#: Binary message data: opcode 1, subscription id (uint32), log time (uint64 ns), then the payload.
MESSAGE_DATA = struct.Struct("<BIQ")
#: Status levels of the protocol.
INFO, WARNING, ERROR = 0, 1, 2


def is_loopback(host: str) -> bool:
    """Whether ``host`` names only this machine (``localhost``, 127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(eq=False)
class _Client:
    """One connection: its subscriptions (channel id -> subscription id) and its outgoing queue."""

    ws: Any
    subs: dict[int, int] = field(default_factory=dict)
    queue: collections.deque[str | bytes] = field(default_factory=collections.deque)
    data: int = 0  # message frames (bytes) in the queue
    dropped: int = 0
    wake: asyncio.Event = field(default_factory=asyncio.Event)

    def put(self, item: str | bytes) -> None:
        if isinstance(item, bytes):
            if self.data >= BACKLOG:  # drop the oldest message frame (the first bytes in the queue)
                i = next(i for i, x in enumerate(self.queue) if isinstance(x, bytes))
                del self.queue[i]
                self.data -= 1
                self.dropped += 1
            self.data += 1
        self.queue.append(item)
        self.wake.set()


class LiveServer:
    """A Foxglove WebSocket server for the testbench channels (both protocol names, see the module).

    Parameters
    ----------
    host : str
        Address to bind (default 127.0.0.1: this machine only).
    port : int
        TCP port (0: any free port; :attr:`port` tells which).
    pace : {"realtime", "fast"}
        Log samples at simulated-time pace, or as soon as they are produced.
    should_stop : callable, optional
        Polled while pacing; when it returns True, :meth:`publish` returns early (Ctrl-C).

    Raises
    ------
    ImportError
        Without the ``websockets`` package (the ``live`` extra).
    RuntimeError
        When the address cannot be bound (in use, not this machine's).
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        pace: str = "fast",
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        if pace not in PACES:
            raise ValueError(f"live pace {pace!r}: expected one of {', '.join(PACES)}")
        from websockets.asyncio.server import serve

        self.host, self.pace = host, pace
        self.should_stop = should_stop or (lambda: False)
        self.messages = 0
        self._ids = itertools.count(1)
        self._topics: dict[str, tuple[str, int]] = {}  # publishing thread: topic -> (schema, id)
        self._adverts: dict[int, dict[str, Any]] = {}  # event loop: id -> advertised channel
        self._clients: set[_Client] = set()
        self._blocks: collections.deque[list[tuple[int, int, bytes]]] = collections.deque()  # event loop
        self._pump: asyncio.Task[None] | None = None
        self._session = str(time.time_ns())
        self._wall0: float | None = None
        self._sim0: int | None = None
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="testbench-live", daemon=True)
        self._thread.start()

        async def start() -> Any:
            return await serve(
                self._serve_client,
                host,
                port,
                subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
                compression=None,  # CDR samples: deflate would cost more than it saves
                max_size=MAX_CLIENT_MESSAGE,
            )

        try:
            self._server: Any = asyncio.run_coroutine_threadsafe(start(), self._loop).result()
        except OSError as exc:
            self._halt()
            raise RuntimeError(exc.strerror or str(exc)) from None
        self.port = int(self._server.sockets[0].getsockname()[1])

    @property
    def url(self) -> str:
        """``ws://host:port``: what to open in Foxglove or Lichtblick."""
        return f"ws://{self.host}:{self.port}"

    # ---- publishing thread ---------------------------------------------------------------------

    def channel(self, topic: str, schema_name: str) -> int:
        """The channel id of ``topic`` (advertised on first use: ROS 2 definition and CDR; a topic
        logged with another schema is unadvertised and advertised afresh under a new id)."""
        known = self._topics.get(topic)
        if known is not None and known[0] == schema_name:
            return known[1]
        if known is not None:
            self._loop.call_soon_threadsafe(self._remove, known[1])
        cid = next(self._ids)
        advert = {
            "id": cid,
            "topic": topic,
            "encoding": ros2_msgs.MESSAGE_ENCODING,
            "schemaName": schema_name,
            "schema": ch.schema_text(schema_name),
            "schemaEncoding": ros2_msgs.SCHEMA_ENCODING,
        }
        self._topics[topic] = (schema_name, cid)
        self._loop.call_soon_threadsafe(self._add, advert)
        return cid

    def restart_clock(self) -> None:
        """Start pacing afresh (a new experiment starts at its own first sample)."""
        self._wall0 = self._sim0 = None

    def _wait_until(self, t_ns: int) -> bool:
        """Sleep until simulated time ``t_ns`` is due; False if told to stop meanwhile."""
        if self._wall0 is None or self._sim0 is None:
            self._wall0, self._sim0 = time.monotonic(), t_ns
        due = self._wall0 + (t_ns - self._sim0) * 1e-9
        while True:
            if self.should_stop():
                return False
            left = due - time.monotonic()
            if left <= 0:
                return True
            time.sleep(min(left, 0.05))

    def publish(
        self,
        times: Sequence[int],
        slots: Sequence[tuple[str, str, Sequence[bytes]]],
        extra: Sequence[tuple[int, str, str, bytes]] = (),
    ) -> int:
        """Log one block: sample ``i`` of every slot ``(topic, schema, messages)`` at ``times[i]``;
        each ``(time, topic, schema, data)`` of ``extra`` before the first sample at or after its time.
        Every channel of the block is advertised before any of its messages.

        Returns
        -------
        int
            Messages logged (fewer than the block holds if told to stop).
        """
        chans = [(self.channel(topic, schema), msgs) for topic, schema, msgs in slots]
        extras = [(int(t), self.channel(topic, schema), data) for t, topic, schema, data in extra]
        realtime = self.pace == "realtime"
        out: list[tuple[int, int, bytes]] = []
        k = n = 0
        for i, t in enumerate(times):
            if realtime and not self._wait_until(int(t)):
                break
            while k < len(extras) and extras[k][0] <= t:
                te, cid, data = extras[k]
                out.append((cid, te, data))
                k += 1
            out.extend((cid, int(t), msgs[i]) for cid, msgs in chans)
            if realtime:  # each sample as it falls due
                n += self._hand_over(out)
                out = []
        n += self._hand_over(out)
        self.messages += n
        return n

    def _hand_over(self, items: list[tuple[int, int, bytes]]) -> int:
        """Give ``items`` (channel id, log time, data) to the event loop, after the channels' adverts."""
        if items:
            self._loop.call_soon_threadsafe(self._dispatch, items)
        return len(items)

    def stop(self) -> None:
        """Let the clients' queues drain (at most :data:`DRAIN_S`), close them and stop the server
        (idempotent)."""
        if self._server is None:
            return

        async def close() -> None:
            deadline = time.monotonic() + DRAIN_S

            def busy() -> bool:
                pumping = self._pump is not None and not self._pump.done()
                return bool(self._blocks) or pumping or any(c.queue for c in self._clients)

            while busy() and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
            self._server.close()
            await self._server.wait_closed()

        asyncio.run_coroutine_threadsafe(close(), self._loop).result()
        self._server = None
        self._halt()

    def _halt(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join()
        self._loop.close()

    # ---- event loop ----------------------------------------------------------------------------

    def _add(self, advert: dict[str, Any]) -> None:
        self._adverts[advert["id"]] = advert
        text = json.dumps({"op": "advertise", "channels": [advert]})
        for client in self._clients:
            client.put(text)

    def _remove(self, cid: int) -> None:
        if self._adverts.pop(cid, None) is None:
            return
        text = json.dumps({"op": "unadvertise", "channelIds": [cid]})
        for client in self._clients:
            client.subs.pop(cid, None)
            client.put(text)

    def _dispatch(self, items: list[tuple[int, int, bytes]]) -> None:
        """Queue a block for the clients, :data:`DISPATCH_SLICE` messages at a time (in order)."""
        self._blocks.append(items)
        if self._pump is None or self._pump.done():
            self._pump = self._loop.create_task(self._pump_blocks())

    async def _pump_blocks(self) -> None:
        while self._blocks:
            items = self._blocks.popleft()
            for start in range(0, len(items), DISPATCH_SLICE):
                self._deliver(items[start : start + DISPATCH_SLICE])
                await asyncio.sleep(0)  # the writers send what is queued

    def _deliver(self, items: list[tuple[int, int, bytes]]) -> None:
        for client in self._clients:
            subs = client.subs
            if not subs:
                continue
            for cid, t, data in items:
                sub = subs.get(cid)
                if sub is not None:
                    client.put(MESSAGE_DATA.pack(1, sub, t) + data)

    @staticmethod
    def _status(client: _Client, level: int, message: str) -> None:
        client.put(json.dumps({"op": "status", "level": level, "message": message}))

    def _on_request(self, client: _Client, raw: str | bytes) -> None:
        if isinstance(raw, bytes):
            self._status(client, ERROR, "this server does not accept client messages (no clientPublish)")
            return
        try:
            req = json.loads(raw)
            op = req["op"]
        except (ValueError, KeyError, TypeError):
            self._status(client, ERROR, "not a JSON request with an op")
            return
        if op == "subscribe":
            for sub in req.get("subscriptions", []):
                sid, cid = sub.get("id"), sub.get("channelId")
                if cid not in self._adverts:
                    self._status(client, ERROR, f"Unknown channel ID: {cid}")
                elif cid in client.subs:
                    self._status(client, WARNING, f"Client is already subscribed to channel: {cid}")
                elif sid in client.subs.values() or not isinstance(sid, int):
                    self._status(client, ERROR, f"Subscription ID was already used: {sid}")
                else:
                    client.subs[cid] = sid
        elif op == "unsubscribe":
            gone = set(req.get("subscriptionIds", []))
            client.subs = {c: s for c, s in client.subs.items() if s not in gone}
        else:
            self._status(client, WARNING, f"operation {str(op)[:40]!r} is not supported by this server")

    async def _serve_client(self, ws: Any) -> None:
        client = _Client(ws)
        info = {
            "op": "serverInfo",
            "name": "testbench",
            "capabilities": [],
            "supportedEncodings": [],
            "metadata": {"subprotocol": ws.subprotocol or ""},
            "sessionId": self._session,
        }
        client.put(json.dumps(info))  # then every channel so far, in one step with joining the set
        if self._adverts:
            client.put(json.dumps({"op": "advertise", "channels": list(self._adverts.values())}))
        self._clients.add(client)
        writer = asyncio.create_task(self._write(client))
        from websockets.exceptions import ConnectionClosed

        try:
            async for raw in ws:
                self._on_request(client, raw)
        except ConnectionClosed:  # a client gone mid-message: nothing to tell it
            pass
        finally:
            self._clients.discard(client)
            writer.cancel()

    @staticmethod
    async def _write(client: _Client) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            while True:
                while not client.queue:
                    client.wake.clear()
                    await client.wake.wait()
                item = client.queue.popleft()
                if isinstance(item, bytes):
                    client.data -= 1
                await client.ws.send(item)
        except ConnectionClosed:
            pass

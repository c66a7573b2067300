"""A Foxglove WebSocket client for tests, speaking the protocol itself: it reads
``serverInfo`` and ``advertise``, subscribes to every advertised channel, and decodes each binary message data frame
by its channel's encoding: JSON, or protobuf by the schema the server advertised (a ``FileDescriptorSet``).

foxglove-sdk 0.30 accepts the subprotocol ``foxglove.sdk.v1`` (the messages of ``foxglove.websocket.v1``, which it
refuses); the client offers both, newest first."""

from __future__ import annotations

import base64
import json
import struct
import threading
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


class FoxgloveClient:
    """Connected to ``url``; a thread reads every frame. ``messages[topic]``: decoded messages, oldest first (dicts,
    protobuf ones as ``json_format.MessageToDict`` gives them)."""

    def __init__(self, url: str) -> None:
        self.ws: ClientConnection = connect(
            url, subprotocols=[Subprotocol(s) for s in SUBPROTOCOLS], open_timeout=20, max_size=None
        ).__enter__()
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}
        self.messages: dict[str, list[dict[str, Any]]] = {}
        self._subs: dict[int, int] = {}
        self._decoders: dict[int, Any] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._on_json(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    sub, _log_time = struct.unpack_from("<IQ", frame, 1)
                    self._on_data(sub, frame[13:])
        except ConnectionClosed:
            return

    def _on_json(self, msg: dict[str, Any]) -> None:
        with self._lock:
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["id"]] = ch

    def _decoder(self, ch: dict[str, Any]) -> Any:
        if ch["encoding"] == "json":
            return json.loads
        assert ch["encoding"] == "protobuf" and ch["schemaEncoding"] == "protobuf", ch
        fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
        return lambda raw: json_format.MessageToDict(cls.FromString(raw), preserving_proto_field_name=True)

    def _on_data(self, sub: int, payload: bytes) -> None:
        with self._lock:
            ch = self.channels[self._subs[sub]]
            decode = self._decoders.get(sub)
            if decode is None:
                decode = self._decoders[sub] = self._decoder(ch)
        msg = decode(payload)
        with self._lock:
            self.messages.setdefault(ch["topic"], []).append(msg)

    def topics(self) -> set[str]:
        with self._lock:
            return {ch["topic"] for ch in self.channels.values()}

    def subscribe_all(self) -> None:
        with self._lock:
            subs = [{"id": i, "channelId": cid} for i, cid in enumerate(self.channels, start=len(self._subs) + 1)]
            self._subs.update({s["id"]: s["channelId"] for s in subs})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def latest(self, topic: str) -> dict[str, Any] | None:
        with self._lock:
            got = self.messages.get(topic)
            return got[-1] if got else None

    def close(self) -> None:
        self.ws.close()
        self._thread.join(10)

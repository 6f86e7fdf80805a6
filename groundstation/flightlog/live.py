"""The live view: the flight log's channels served over the Foxglove SDK's WebSocket server.

`groundstation fly --foxglove [HOST:PORT]` starts one server for the session; every
:class:`~groundstation.flightlog.FlightRecorder` given it mirrors each message it writes to
the log (same topic, schema and bytes) onto the server from its writer thread, so a
Foxglove client (`ws://HOST:PORT`) sees the flight as it is recorded, and the control loop
does no more than without it. The server's channels live as long as the server: a second
flight of the same session reuses them. The flight's channels are created before the server
starts (`channels`), so no client ever connects while one is being created.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import foxglove

DEFAULT_ADDRESS = "127.0.0.1:8765"


class ChannelSpec(NamedTuple):
    """One channel: its topic, schema (name, encoding, bytes) and message encoding."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str


@dataclass(frozen=True)
class LiveAddress:
    """Where the WebSocket server listens."""

    host: str
    port: int

    @classmethod
    def parse(cls, text: str, flag: str = "--foxglove") -> LiveAddress:
        """`HOST:PORT` (HOST an IP address or `localhost`, PORT 0..65535, 0 = any free
        port); raises ValueError naming `flag`, the field and the allowed range."""
        host, sep, port_text = text.rpartition(":")
        if not sep:
            raise ValueError(f"{flag} {text!r}: expected HOST:PORT, e.g. {DEFAULT_ADDRESS}")
        host = host.strip("[]")
        if host != "localhost":
            try:
                ipaddress.ip_address(host)
            except ValueError:
                raise ValueError(
                    f"{flag} {text!r}: host {host!r} is not an IP address or localhost"
                ) from None
        try:
            port = int(port_text)
        except ValueError:
            port = -1
        if not 0 <= port <= 65535:
            raise ValueError(f"{flag} {text!r}: port {port_text!r}: allowed 0..65535")
        return cls(host, port)


class LiveServer:
    """A running Foxglove WebSocket server with its own SDK context (nothing else logs to
    it). `port` is the bound port (useful with port 0)."""

    def __init__(
        self,
        address: LiveAddress,
        channels: Iterable[ChannelSpec] = (),
        name: str = "multilift ground station",
    ) -> None:
        """Creates `channels` (e.g. :func:`~groundstation.flightlog.recorder.flight_channels`),
        then listens; raises OSError naming the address if the server cannot listen there."""
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        for spec in channels:
            self.channel(*spec)
        try:
            self._server = foxglove.start_server(
                name=name, host=address.host, port=address.port, context=self._context
            )
        except RuntimeError as exc:
            raise OSError(f"--foxglove {address.host}:{address.port}: {exc}") from exc
        self.host = address.host
        self.port = self._server.port

    def channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
    ) -> foxglove.Channel:
        """The server's channel for `topic` (created on first use, then shared)."""
        if topic not in self._channels:
            schema = foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
            self._channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding=message_encoding, context=self._context
            )
        return self._channels[topic]

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        self._server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

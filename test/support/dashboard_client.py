"""Talking to a running dashboard over raw HTTP and its WebSocket, as a browser would."""

from __future__ import annotations

import http.client
import re
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any
from urllib.parse import urlsplit

from jointctl_ros.ros.processes import NodeProcess
from test.support.processes import wait_output

# Only 127.0.0.1 is ever connected to; foreign names appear only in the headers sent. The
# viser wire format is read here (zstd-compressed msgpack windows), enough to find a widget
# by its label, press it and read the markdown the page shows.

#: the page's URL, its port and its path (the token; a dashboard without one has "/")
URL = re.compile(r"dashboard at (http://127\.0\.0\.1:(\d+)(/[\w-]*/?))")


def page_address(proc: NodeProcess, timeout: float = 60.0) -> tuple[str, int, str]:
    """(url, port, path with the token) from the dashboard's log line."""
    m = URL.search(wait_output(proc, URL.pattern, timeout))
    assert m is not None
    return m[1], int(m[2]), m[3]


def http_status(port: int, path: str, headers: dict[str, str]) -> tuple[int, str]:
    """(status, body start) of a GET with exactly ``headers`` (Host included)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
        for name, value in headers.items():
            conn.putheader(name, value)
        conn.endheaders()
        response = conn.getresponse()
        status = response.status
        return status, "" if status == 101 else response.read(200).decode(errors="replace")
    finally:
        conn.close()


def ws_handshake_status(port: int, path: str, headers: dict[str, str]) -> int:
    """The status of a WebSocket opening handshake (101: opened) with ``headers`` added."""
    import viser

    upgrade = {
        "Upgrade": "websocket",
        "Connection": "Upgrade",
        "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
        "Sec-WebSocket-Version": "13",
        "Sec-WebSocket-Protocol": f"viser-v{viser.__version__}",
    }
    status, _body = http_status(port, path, {**headers, **upgrade})
    return status


class PageSocket:
    """The page's WebSocket, opened as the page opens it; messages kept as dicts."""

    def __init__(self, url: str) -> None:
        import viser
        from websockets.sync.client import connect

        parts = urlsplit(url)
        self.ws = connect(
            f"ws://{parts.netloc}{parts.path.rstrip('/')}",
            origin=f"http://{parts.netloc}",  # type: ignore[arg-type]
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
            open_timeout=20,
        )
        self.messages: list[dict[str, Any]] = []
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        # viser counts a client as connected from its first camera message on
        self.send(
            "ViewerCameraMessage",
            wxyz=(1.0, 0.0, 0.0, 0.0),
            position=(1.0, 1.0, 1.0),
            fov=1.0,
            near=0.01,
            far=100.0,
            image_height=600,
            image_width=800,
            look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0),
        )

    def _read(self) -> None:
        import msgspec
        import zstandard

        decompress = zstandard.ZstdDecompressor()
        try:
            for frame in self.ws:
                assert isinstance(frame, bytes)
                size = int.from_bytes(frame[:8], "little")
                compressed = int.from_bytes(frame[8:16], "little")
                inner = decompress.decompress(frame[16 : 16 + compressed], max_output_size=size)
                window = msgspec.msgpack.decode(inner)
                with self._changed:
                    self.messages.extend(window["messages"])
                    self._changed.notify_all()
        except Exception:  # closed: the waits below time out with what was seen
            with self._changed:
                self._changed.notify_all()

    def send(self, type_: str, **fields: Any) -> None:
        import msgspec

        self.ws.send(msgspec.msgpack.encode({"type": type_, **fields}))

    def count(self) -> int:
        with self._changed:
            return len(self.messages)

    def wait(
        self, predicate: Callable[[list[dict[str, Any]]], Any], timeout: float, what: str
    ) -> Any:
        with self._changed:
            value = predicate(self.messages)
            if not value and not self._changed.wait_for(lambda: predicate(self.messages), timeout):
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            return predicate(self.messages)

    def widget(self, label: str, timeout: float = 60.0) -> str:
        """The uuid of the input labelled ``label`` (once the page has built it); folders
        are not inputs, though one may have the same label."""

        def find(messages: list[dict[str, Any]]) -> str | None:
            for m in messages:
                props = m.get("props")
                if m.get("type") == "GuiFolderMessage":
                    continue
                if isinstance(props, dict) and props.get("label") == label:
                    return str(m["uuid"])
            return None

        return str(self.wait(find, timeout, f"the widget {label!r}"))

    def wait_markdown(self, pattern: str, timeout: float, since: int = 0) -> str:
        """The first markdown content matching ``pattern`` (regex) among the messages
        from index ``since`` on."""
        regex = re.compile(pattern)

        def seen(messages: list[dict[str, Any]]) -> str | None:
            return next((t for t in markdown_texts(messages[since:]) if regex.search(t)), None)

        return str(self.wait(seen, timeout, f"markdown /{pattern}/"))

    def click(self, label: str) -> None:
        self.send("GuiUpdateMessage", uuid=self.widget(label), updates={"value": True})

    def close(self) -> None:
        self.ws.close()
        self._thread.join(10)


def markdown_texts(messages: list[dict[str, Any]]) -> list[str]:
    """Every markdown content the messages create or set, in order."""
    texts = []
    for m in messages:
        if m.get("type") == "GuiMarkdownMessage":
            texts.append(m["props"]["_markdown"])
        elif m.get("type") == "GuiUpdateMessage" and "_markdown" in m.get("updates", {}):
            texts.append(m["updates"]["_markdown"])
    return texts


@contextmanager
def page_socket(url: str) -> Iterator[PageSocket]:
    sock = PageSocket(url)
    try:
        yield sock
    finally:
        sock.close()

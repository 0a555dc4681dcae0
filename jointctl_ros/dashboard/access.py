"""Who may use the dashboard's server: the Host, the Origin and the per-run token."""

from __future__ import annotations

import contextlib
import hmac
import http
import secrets
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import Any

#: environment variable a launcher (bringup) passes its token in; not a ROS parameter,
#: which anyone on the domain could read
TOKEN_ENV = "JOINTCTL_DASHBOARD_TOKEN"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
WILDCARDS = ("0.0.0.0", "::", "")
#: a page sends GUI updates and camera poses; nothing it needs comes near this
MAX_MESSAGE_BYTES = 1 << 20
MIN_TOKEN_CHARS = 16

_install_lock = threading.Lock()


def new_token() -> str:
    """A fresh secret for one run (URL-safe, 192 bits)."""
    return secrets.token_urlsafe(24)


def host_name(host: str) -> str:
    """``host`` as it appears in a Host header (IPv6 addresses in brackets), lower case."""
    host = host.strip().lower()
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def page_url(host: str, port: int, token: str) -> str:
    """The URL to open: the page, token included (a wildcard host shown as 127.0.0.1)."""
    shown = "127.0.0.1" if host.strip() in WILDCARDS else host_name(host)
    return f"http://{shown}:{port}/{token}/"


@dataclass(frozen=True)
class Access:
    """The accepted Host values (``name:port``, lower case) and the token."""

    hosts: frozenset[str]
    token: str

    @classmethod
    def for_server(
        cls, host: str, port: int, token: str, allowed_hosts: Iterable[str] = ()
    ) -> Access:
        if len(token) < MIN_TOKEN_CHARS or not all(c.isalnum() or c in "-_" for c in token):
            raise ValueError(
                f"the dashboard token must be >= {MIN_TOKEN_CHARS} characters of A-Z a-z 0-9 - _"
            )
        names = {*LOOPBACK_NAMES, *(host_name(h) for h in allowed_hosts if h.strip())}
        if host.strip() not in WILDCARDS:
            names.add(host_name(host))
        return cls(frozenset(f"{name}:{port}" for name in names), token)

    def path(self) -> str:
        """The page's path, token included."""
        return f"/{self.token}/"

    def refusal(self, path: str, headers: Any) -> str | None:
        """Why a request for ``path`` with ``headers`` (``get_all(name)`` -> list) is
        refused, or None when it may proceed."""
        hosts = headers.get_all("Host")
        if len(hosts) != 1 or hosts[0].strip().lower() not in self.hosts:
            return "the Host header does not name this dashboard"
        origins = headers.get_all("Origin")
        if origins and (
            len(origins) != 1 or origins[0].strip().lower() != f"http://{hosts[0].strip().lower()}"
        ):
            return "the Origin is not this dashboard's page"
        first = path.partition("?")[0].lstrip("/").partition("/")[0]
        if not hmac.compare_digest(first.encode(), self.token.encode()):
            return "the token is missing or wrong: open the URL the dashboard printed"
        return None

    def strip(self, path: str) -> str:
        """The path viser knows: without the token."""
        rest = path[len(self.token) + 1 :]
        return rest if rest.startswith("/") else "/" + rest


def guard(
    current: Callable[[], Access | None], inner: Callable[..., Any] | None
) -> Callable[..., Any]:
    """A ``process_request`` hook: refuse, or hand viser the request without the token.
    ``current()`` is the policy in force; None (the port not known yet) refuses all.

    viser serves the page and its WebSocket from one ``websockets`` server and checks no
    header. The check here runs in that server's ``process_request`` hook, before viser's
    own handler sees any request (HTTP or WebSocket upgrade):

    * ``Host`` must be one of the names the page is served under (loopback names with the
      port, the configured ``host`` and ``allowed_hosts``): a foreign name is a
      DNS-rebinding page that resolved its own name to this address.
    * ``Origin``, when the browser sends one, must be the page's own (``http://<Host>``): a
      page of another site may open a WebSocket to 127.0.0.1, only the server can refuse it.
    * The path must start with ``/<token>``, a secret made per run: viser's client opens its
      WebSocket at the page's URL without the query, so the token lives in the path, where
      the page's own WebSocket carries it by itself.

    Refusals are plain-text 403 answers; the WebSocket is never opened. See
    docs/dashboard.md.
    """

    def process_request(connection: Any, request: Any) -> Any:
        access = current()
        reason = "not ready" if access is None else access.refusal(request.path, request.headers)
        if access is None or reason is not None:
            return connection.respond(http.HTTPStatus.FORBIDDEN, f"refused: {reason}\n")
        if inner is None:
            return None
        return inner(connection, replace(request, path=access.strip(request.path)))

    return process_request


def serve(
    host: str,
    port: int,
    token: str,
    allowed_hosts: Iterable[str] = (),
    reject: Callable[[Exception], None] | None = None,
) -> tuple[Any, Access]:
    """A started ``viser.ViserServer`` on ``host:port`` whose every request passes the
    :class:`Access` returned with it (the port is the one bound, also for port 0), and
    whose pages may change widget values only (:func:`values_only`; ``reject`` hears of
    every other update).

    viser opens its ``websockets`` server in its constructor; the hook is added to that
    call, and this fails closed (the server stopped, RuntimeError raised) if viser
    started a server some other way.
    """
    import viser
    import websockets.asyncio.server as ws_server

    Access.for_server(host, port, token, allowed_hosts)  # refuses a bad token before binding
    policy: list[Access] = []
    guarded: list[bool] = []
    original = ws_server.serve

    def serve_guarded(*args: Any, **kwargs: Any) -> Any:
        current = lambda: policy[0] if policy else None  # noqa: E731
        kwargs["process_request"] = guard(current, kwargs.get("process_request"))
        kwargs["max_size"] = MAX_MESSAGE_BYTES
        guarded.append(True)
        return original(*args, **kwargs)

    with _guarded_serve(ws_server, serve_guarded, original):
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if not guarded:
        server.stop()
        raise RuntimeError("viser did not start its server through websockets' serve(): unguarded")
    try:
        values_only(server, reject or (lambda _exc: None))
    except (AttributeError, KeyError, ValueError) as exc:
        server.stop()
        raise RuntimeError(f"viser's GUI update handler was not found: {exc}") from exc
    access = Access.for_server(host, server.get_port(), token, allowed_hosts)
    policy.append(access)
    return server, access


def values_only(server: Any, reject: Callable[[Exception], None]) -> None:
    """Let a page change widgets' values and nothing else.

    viser sets whatever attribute of its widget state an update names (its callbacks,
    its ``removed`` flag, ...), and casts a value with the widget's type, which raises on
    a value that does not convert; it also acts on messages the dashboard has no use
    for, one of which (``ShareUrlRequest``) opens a tunnel to viser's public share
    server. Only value updates are handed on (camera poses go to each client's own
    handler, untouched); every other message a page sends is refused here, and so is a
    value viser cannot cast.
    """
    from viser import _messages

    handler = server.gui._handle_gui_updates
    websock = server._websock_server
    others = [cls for cls in websock._incoming_handlers if cls is not _messages.GuiUpdateMessage]
    websock.unregister_handler(_messages.GuiUpdateMessage, handler)

    async def values(client_id: Any, message: Any) -> None:
        if not isinstance(message.updates, dict) or set(message.updates) != {"value"}:
            reject(ValueError(f"a page's update of {sorted(message.updates)}: only values"))
            return
        try:
            await handler(client_id, message)
        except (TypeError, ValueError, OverflowError) as exc:
            reject(exc)

    def refuse(_client_id: Any, message: Any) -> None:
        reject(ValueError(f"a page's {type(message).__name__}: not taken by the dashboard"))

    websock.register_handler(_messages.GuiUpdateMessage, values)
    for cls in others:
        websock.unregister_handler(cls)
        websock.register_handler(cls, refuse)


@contextlib.contextmanager
def _guarded_serve(module: Any, guarded: Callable[..., Any], original: Any) -> Iterator[None]:
    # One server at a time: the replacement is visible to the whole process while viser
    # starts (its constructor returns only once the server listens).
    with _install_lock:
        module.serve = guarded
        try:
            yield
        finally:
            module.serve = original

"""A TCP link that can be cut and restored: the cable between two routers of a fleet spread over several.

:class:`TcpLink` listens on a loopback port and forwards every connection to a target address byte for byte, both
ways. :meth:`TcpLink.cut` closes every connection it carries and stops listening, so the router on the near side
sees its link fail and its reconnection attempts refused, as when a cable is pulled or a switch reboots;
:meth:`TcpLink.restore` listens again on the same port. Real sockets between real router processes: what a test of
a link between routers needs on one machine, which has no ``tc`` to cut a path.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from types import TracebackType

BUFFER_BYTES = 65536


class TcpLink:
    """Forwards ``listen_host:port`` (a free port unless given) to ``target``; a context manager."""

    def __init__(self, target: tuple[str, int], listen_host: str = "127.0.0.1", port: int = 0) -> None:
        self.target = target
        self.listen_host = listen_host
        self.port = port
        self.connections = 0
        """Connections accepted so far."""
        self.cuts = 0
        self._lock = threading.Lock()
        self._open: set[socket.socket] = set()
        self._listener: socket.socket | None = None
        self._closed = False

    @property
    def endpoint(self) -> str:
        """The Zenoh endpoint of the near side (``tcp/HOST:PORT``)."""
        return f"tcp/{self.listen_host}:{self.port}"

    @property
    def up(self) -> bool:
        return self._listener is not None

    def __enter__(self) -> TcpLink:
        self.restore()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def restore(self) -> None:
        """Listen (again, on the same port) and forward what comes."""
        with self._lock:
            if self._listener is not None or self._closed:
                return
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((self.listen_host, self.port))
            ls.listen(16)
            self.port = ls.getsockname()[1]
            self._listener = ls
        threading.Thread(target=self._accept, args=(ls,), name=f"link :{self.port}", daemon=True).start()

    def cut(self) -> None:
        """Stop listening and close every connection carried (both ends see the link fail)."""
        with self._lock:
            ls, self._listener = self._listener, None
            carried, self._open = self._open, set()
            self.cuts += ls is not None
        for s in ([ls] if ls is not None else []) + list(carried):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        self.cut()
        self._closed = True

    def _accept(self, ls: socket.socket) -> None:
        while True:
            try:
                near, _ = ls.accept()
            except OSError:
                return  # cut: the listener was closed
            try:
                far = socket.create_connection(self.target, timeout=5.0)
                far.settimeout(None)
            except OSError:
                near.close()
                continue
            with self._lock:
                if self._listener is not ls:  # cut meanwhile
                    near.close()
                    far.close()
                    return
                self._open |= {near, far}
                self.connections += 1
            for a, b in ((near, far), (far, near)):
                threading.Thread(target=self._pump, args=(a, b), name=f"link :{self.port} pump", daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(BUFFER_BYTES):
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
            with self._lock:
                self._open -= {src, dst}
            src.close()  # the other pump, woken by the shutdown, closes the other socket

"""A loopback TCP proxy for the fault tests: forwards 127.0.0.1:port to a target and, when armed, cuts every
connection once N bytes (both directions together) have passed: the link dropping at an exact byte."""

from __future__ import annotations

import contextlib
import selectors
import socket
import struct
import threading


class CuttingProxy:
    """``arm(n)``: cut after n more bytes; ``arm_answer_lost(pattern)``: the next time the client sends
    ``pattern`` it reaches the server whole (which then sees the client leave), but the server's answer never
    reaches the client; ``down``: refuse new connections (closed at once)."""

    def __init__(self, target_port: int, target_host: str = "127.0.0.1") -> None:
        self.target = (target_host, target_port)
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port: int = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._budget: int | None = None  # bytes left before the cut; None: not armed
        self._pattern: bytes | None = None
        self._stall: tuple[bytes, int] | None = None  # (pattern, occurrences left before the answers stop)
        self.stalled = threading.Event()
        self.cuts = 0
        self.down = False
        self._conns: set[socket.socket] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="cutting-proxy", daemon=True)
        self._thread.start()

    def arm(self, n_bytes: int) -> None:
        with self._lock:
            self._budget = max(0, int(n_bytes))

    def arm_answer_lost(self, pattern: bytes) -> None:
        with self._lock:
            self._pattern = pattern

    def stall_after(self, pattern: bytes, n: int) -> None:
        """After the client has sent ``pattern`` ``n`` times, the server's answers stop reaching it (the link
        hangs): the server has what it was sent, the client waits."""
        with self._lock:
            self._stall = (pattern, int(n))

    def _stall_hit(self, data: bytes) -> None:
        with self._lock:
            if self._stall is None:
                return
            pattern, left = self._stall
            left -= data.count(pattern)
            if left <= 0:
                self._stall = None
                self.stalled.set()
            else:
                self._stall = (pattern, left)

    def disarm(self) -> None:
        with self._lock:
            self._budget = None
            self._pattern = None

    def _hit(self, data: bytes) -> bool:
        with self._lock:
            if self._pattern is not None and self._pattern in data:
                self._pattern = None
                self.cuts += 1
                return True
            return False

    def _take(self, n: int) -> tuple[int, bool]:
        """How many of n bytes may pass, and whether the cut comes after them."""
        with self._lock:
            if self._budget is None:
                return n, False
            k = min(n, self._budget)
            self._budget -= k
            if self._budget == 0:
                self._budget = None
                self.cuts += 1
                return k, True
            return k, False

    def _accept(self) -> None:
        self._listener.settimeout(0.2)
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if self.down:
                _hard_close(client)
                continue
            try:
                server = socket.create_connection(self.target, timeout=10)
            except OSError:
                _hard_close(client)
                continue
            threading.Thread(target=self._pump, args=(client, server), daemon=True).start()

    def _pump(self, a: socket.socket, b: socket.socket) -> None:
        with self._lock:
            self._conns |= {a, b}
        sel = selectors.DefaultSelector()
        sel.register(a, selectors.EVENT_READ, b)
        sel.register(b, selectors.EVENT_READ, a)
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(timeout=0.2):
                    src: socket.socket = key.fileobj  # type: ignore[assignment]
                    dst: socket.socket = key.data
                    try:
                        data = src.recv(65536)
                    except OSError:
                        return
                    if not data:
                        return
                    if src is a:
                        self._stall_hit(data)
                    elif self.stalled.is_set():
                        continue  # the answer is held back: the client hangs
                    if src is a and self._hit(data):
                        dst.sendall(data)
                        _hard_close(a)  # the client loses the link ...
                        with contextlib.suppress(OSError):
                            b.shutdown(socket.SHUT_WR)  # ... the server reads all it was sent, then the end
                            while b.recv(65536):
                                pass  # its answer goes nowhere
                        return
                    k, cut = self._take(len(data))
                    if k:
                        try:
                            dst.sendall(data[:k])
                        except OSError:
                            return
                    if cut:
                        self.cut_all()
                        return
        finally:
            sel.close()
            for s in (a, b):
                _hard_close(s)
            with self._lock:
                self._conns -= {a, b}

    def cut_all(self) -> None:
        """Drop every open connection now (RST, as a dead link or a middlebox would)."""
        with self._lock:
            conns = list(self._conns)
        for s in conns:
            _hard_close(s)

    def close(self) -> None:
        self._stop.set()
        self._listener.close()
        self.cut_all()
        self._thread.join(10)

    def __enter__(self) -> CuttingProxy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _hard_close(s: socket.socket) -> None:
    with contextlib.suppress(OSError):
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    with contextlib.suppress(OSError):
        s.close()

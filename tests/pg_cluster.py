"""A throwaway PostgreSQL cluster for the tests: initdb into a temporary folder, `postgres` on 127.0.0.1 (a free
port) and on a Unix socket in that folder, trust authentication. One per test session (conftest).

fsync is off (cheap), which still survives a killed server: each commit's WAL reaches the kernel; so
synchronous_commit stays on, and a commit the client saw survives a server restart (the fault tests rely on it).

Needs the PostgreSQL server binaries (initdb, postgres) on PATH, or in $PG_BINDIR. Running as root (CI), the
server runs as the unprivileged `postgres` user (else `nobody`), since PostgreSQL refuses to run as root.
"""

from __future__ import annotations

import os
import pwd
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import psycopg

SUPERUSER = "postgres"


class PgUnavailable(RuntimeError):  # noqa: N818 - reads as what happened
    """The PostgreSQL binaries are missing or the cluster would not start: the message says what to do."""


def find_bindir() -> Path:
    """The folder holding initdb and postgres ($PG_BINDIR, else PATH, else Debian's /usr/lib/postgresql/N/bin)."""
    env = os.environ.get("PG_BINDIR")
    if env:
        if (Path(env) / "initdb").exists() and (Path(env) / "postgres").exists():
            return Path(env)
        raise PgUnavailable(f"PG_BINDIR={env} holds no initdb and postgres: point it at PostgreSQL's bin folder")
    candidates: list[Path] = []
    found = shutil.which("initdb")
    if found:
        candidates.append(Path(found).resolve().parent)
    candidates += sorted(Path("/usr/lib/postgresql").glob("*/bin"), reverse=True)
    too_old: list[str] = []
    for d in candidates:
        if (d / "initdb").exists() and (d / "postgres").exists():
            major = _major_version(d / "postgres")
            if major is not None and major < MIN_MAJOR:
                too_old.append(f"{d} is PostgreSQL {major}")
                continue
            return d
    if too_old:
        raise PgUnavailable(
            f"the office tests need a PostgreSQL >= {MIN_MAJOR} server; found only {', '.join(too_old)}: install a "
            "newer one or set PG_BINDIR to its bin folder"
        )
    raise PgUnavailable(
        "the office tests need a PostgreSQL >= 15 server: initdb and postgres were not found on PATH "
        "(nor in $PG_BINDIR or /usr/lib/postgresql/*/bin); install it (Debian: apt-get install postgresql) "
        "or set PG_BINDIR to the folder that holds them"
    )


MIN_MAJOR = 15  # the office's requirement (README)


def _major_version(postgres: Path) -> int | None:
    """The major version `postgres --version` prints (None if it cannot say)."""
    try:
        out = subprocess.run([str(postgres), "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    m = re.search(r"(\d+)(?:\.\d+)?", out)
    return int(m.group(1)) if m else None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run_as() -> pwd.struct_passwd | None:
    """The account the server runs under when we are root (PostgreSQL refuses root); None: ourselves."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        try:
            return pwd.getpwnam(name)
        except KeyError:
            continue
    raise PgUnavailable("running as root and no 'postgres' or 'nobody' account to run the PostgreSQL server as")


class PgCluster:
    """One cluster: ``start()``, ``stop(mode)``, ``url(db)``, ``create_database(name, template)``."""

    def __init__(self, base: Path | None = None, *, max_connections: int = 120) -> None:
        self.bindir = find_bindir()
        self.user = _run_as()
        self.base = Path(base) if base else Path(tempfile.mkdtemp(prefix="tiltdeck-pg-"))
        self.data = self.base / "data"
        self.sockdir = self.base / "sock"
        self.logfile = self.base / "postgres.log"
        self.port = _free_port()
        self.max_connections = max_connections
        self.proc: subprocess.Popen[bytes] | None = None
        self._initdb()

    # --- life cycle -------------------------------------------------------------------------------------------
    @property
    def _uid(self) -> int | None:
        return None if self.user is None else self.user.pw_uid

    @property
    def _gid(self) -> int | None:
        return None if self.user is None else self.user.pw_gid

    @property
    def _groups(self) -> list[int] | None:
        return None if self.user is None else []

    def _chown(self, path: Path) -> None:
        if self.user is not None:
            os.chown(path, self.user.pw_uid, self.user.pw_gid)

    def _initdb(self) -> None:
        self.base.mkdir(parents=True, exist_ok=True)
        self.sockdir.mkdir(exist_ok=True)
        for p in (self.base, self.sockdir):
            self._chown(p)
            p.chmod(0o700)
        env = {**_clean_env(), "LC_ALL": "C"}
        res = subprocess.run(
            [
                str(self.bindir / "initdb"),
                "-D",
                str(self.data),
                "-U",
                SUPERUSER,
                "--auth=trust",
                "-E",
                "UTF8",
                "--locale=C",
                "--no-sync",
                "--no-instructions",
            ],
            cwd=self.base,
            env=env,
            capture_output=True,
            text=True,
            check=False,
            user=self._uid,
            group=self._gid,
            extra_groups=self._groups,
        )
        if res.returncode != 0:
            raise PgUnavailable(f"initdb failed ({res.returncode}): {res.stderr.strip() or res.stdout.strip()}")

    def start(self, timeout_s: float = 60.0) -> None:
        """Start the server and wait until it accepts connections (a generous bound, not a speed assertion)."""
        if self.proc is not None and self.proc.poll() is None:
            return
        log = open(self.logfile, "ab")  # noqa: SIM115 - handed to the child, closed below
        try:
            self.proc = subprocess.Popen(
                [
                    str(self.bindir / "postgres"),
                    "-D",
                    str(self.data),
                    "-p",
                    str(self.port),
                    "-k",
                    str(self.sockdir),
                    "-c",
                    "listen_addresses=127.0.0.1",
                    "-c",
                    "fsync=off",
                    "-c",
                    "full_page_writes=off",
                    "-c",
                    "shared_buffers=16MB",
                    "-c",
                    f"max_connections={self.max_connections}",
                    "-c",
                    "max_wal_size=256MB",
                    "-c",
                    "log_min_messages=warning",
                    "-c",
                    "logging_collector=off",
                ],
                cwd=self.base,
                env={**_clean_env(), "LC_ALL": "C"},
                stdout=log,
                stderr=subprocess.STDOUT,
                # same process group as the tests: a Ctrl-C stops the server too (a fast shutdown)
                user=self._uid,
                group=self._gid,
                extra_groups=self._groups,
            )
        finally:
            log.close()
        deadline = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                raise PgUnavailable(f"postgres exited with {self.proc.returncode} at start: {self.log_tail()}")
            try:
                with psycopg.connect(self.dsn(), connect_timeout=2):
                    return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    self.stop("immediate")
                    raise PgUnavailable(
                        f"postgres did not accept connections in {timeout_s:.0f} s: {self.log_tail()}"
                    ) from None
                time.sleep(0.05)

    def stop(self, mode: str = "fast", timeout_s: float = 60.0) -> None:
        """Stop: ``fast`` (SIGINT: roll back, clean shutdown), ``immediate`` (SIGQUIT: like a crash, WAL recovery
        at the next start) or ``kill`` (SIGKILL the postmaster)."""
        proc, self.proc = self.proc, None
        if proc is None or proc.poll() is not None:
            return
        if mode == "kill":
            proc.kill()  # the backends notice their postmaster is gone and exit
        else:
            proc.send_signal({"fast": signal.SIGINT, "immediate": signal.SIGQUIT}[mode])
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)
        if mode == "kill":
            # backends of a killed postmaster may linger a moment; the next start needs the shared memory freed
            (self.data / "postmaster.pid").unlink(missing_ok=True)

    def restart(self, mode: str = "immediate") -> None:
        """Stop (default: crash-like) and start again on the same port."""
        self.stop(mode)
        self.start()

    def destroy(self) -> None:
        """Stop and delete the folder."""
        self.stop("fast")
        shutil.rmtree(self.base, ignore_errors=True)

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_tail(self, n: int = 20) -> str:
        try:
            return "\n".join(self.logfile.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return "(no server log)"

    # --- addresses --------------------------------------------------------------------------------------------
    def dsn(self, dbname: str = "postgres") -> str:
        """A libpq connection string over TCP loopback."""
        return f"host=127.0.0.1 port={self.port} user={SUPERUSER} dbname={dbname}"

    def url(self, dbname: str = "postgres") -> str:
        """A SQLAlchemy URL over TCP loopback (``postgresql+psycopg://postgres@127.0.0.1:PORT/DB``)."""
        return f"postgresql+psycopg://{SUPERUSER}@127.0.0.1:{self.port}/{dbname}"

    def socket_url(self, dbname: str = "postgres") -> str:
        """A SQLAlchemy URL over the Unix socket in the cluster's folder."""
        return f"postgresql+psycopg://{SUPERUSER}@/{dbname}?host={self.sockdir}&port={self.port}"

    # --- databases --------------------------------------------------------------------------------------------
    def execute(self, sql: str, dbname: str = "postgres") -> None:
        with psycopg.connect(self.dsn(dbname), autocommit=True) as conn:
            conn.execute(sql)  # type: ignore[arg-type]

    def create_database(self, name: str, template: str | None = None) -> str:
        """A new database (copied from ``template`` when given: cheap, a file copy); returns its URL."""
        tmpl = f' TEMPLATE "{template}"' if template else ""
        self.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        self.execute(f'CREATE DATABASE "{name}"{tmpl}')
        return self.url(name)

    def drop_database(self, name: str) -> None:
        self.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _clean_env() -> dict[str, str]:
    """The environment without PG* variables (a developer's PGHOST must not redirect the throwaway cluster)."""
    return {k: v for k, v in os.environ.items() if not k.startswith("PG")}

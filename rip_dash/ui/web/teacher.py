"""The teacher's view: a small HTTP server of its own, opened only by a random token.

``rip-dash serve --lab NAME`` starts it (:func:`start_teacher`) in the process that runs the
front (or the one dashboard process), on the dashboard's host and its own port, and prints
its address. It reads the class database (:mod:`rip_dash.lab.classdb`), which every worker
process writes, so it shows the students of every process. Standard library only: no viser,
so the front of ``--workers N`` stays small.

URL layout (``TOKEN`` is :func:`secrets.token_urlsafe`, compared in constant time; any other
path, or a wrong token, is 403)::

    GET  /TOKEN/                     the page (self-contained HTML, refreshes every 2 s)
    GET  /TOKEN/teacher.js           its script (no CDN, nothing from elsewhere)
    GET  /TOKEN/table.json[?lab=ID]  the class: questions, one row per student (steps 0-based)
    GET  /TOKEN/results.csv[?lab=ID] the CSV of ``rip-dash lab results --csv``
    POST /TOKEN/move                 {"lab": ID, "step": k}: move everyone to the 0-based step k

Everything a student typed reaches the page as text only: the page's script writes it with
``textContent`` and the first table is written with :func:`html.escape`; a Content Security
Policy allows no script but the page's own file (no inline script at all).
"""

from __future__ import annotations

import hmac
import html
import json
import logging
import secrets
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from rip_dash.errors import RipDashError
from rip_dash.lab.classdb import ClassDB, ClassDBError
from rip_dash.lab.classview import ClassTable, class_table, table_csv, table_json
from rip_dash.lab.model import Lab, LabError, load_lab, shipped_labs

__all__ = ["MAX_BODY", "TeacherError", "TeacherServer", "start_teacher", "teacher_port"]

log = logging.getLogger("rip_dash.ui.teacher")

#: Largest request body read [bytes].
MAX_BODY = 4096
_FILES = Path(__file__).resolve().parents[2] / "data" / "teacher"
_PAGE = (_FILES / "teacher.html").read_text(encoding="utf-8")
_SCRIPT = (_FILES / "teacher.js").read_bytes()


class TeacherError(RipDashError):
    """The teacher's view cannot start (a port in use, an unusable database)."""


def teacher_port(dashboard_port: int, requested: int | None) -> int:
    """The teacher view's port: ``requested``, else the dashboard's port + 1 (0 when that is 0)."""
    if requested is not None:
        if not 0 <= requested <= 65535:
            raise TeacherError(f"--teacher-port must be in [0, 65535], got {requested}")
        return requested
    return dashboard_port + 1 if 0 < dashboard_port < 65535 else 0


class TeacherServer:
    """The teacher's view of ``lab`` (and of every other lab in the database).

    Parameters
    ----------
    class_db : path
        The class database.
    lab : str, optional
        The lab shown first: a shipped lab's name or a lab file (as ``serve --lab``).
    host : str
        Interface to bind (the dashboard's).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    token : str, optional
        The secret in the address (default: a new :func:`secrets.token_urlsafe`).
    """

    def __init__(
        self,
        class_db: str | Path,
        lab: str | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        token: str | None = None,
    ) -> None:
        from rip_dash.lab.classdb import lab_id

        self.db = ClassDB(class_db)
        self.token = token if token is not None else secrets.token_urlsafe(24)
        if len(self.token) < 16:
            raise TeacherError("the teacher token must have at least 16 characters")
        self.labs: dict[str, Lab | None] = {}  # id -> the lab file when at hand
        self.default: str | None = None
        if lab is not None:
            self.default = lab_id(lab)
            self.labs[self.default] = load_lab(lab)
        self.host = host
        try:
            self.httpd = ThreadingHTTPServer((host, port), _handler(self))
        except OSError as exc:
            raise TeacherError(
                f"the teacher view cannot listen on {host}:{port}: {exc.strerror or exc}"
            ) from None
        self.httpd.daemon_threads = True
        self.thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        """The port actually bound."""
        return int(self.httpd.server_address[1])

    @property
    def url(self) -> str:
        """The teacher's address, with its token."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::", "") else self.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}/{self.token}/"

    def start(self) -> TeacherServer:
        """Serve on a daemon thread; returns self."""
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="teacher-view", daemon=True)
        self.thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the socket."""
        if self.thread is not None:
            self.httpd.shutdown()
            self.thread.join(5.0)
        self.httpd.server_close()

    # -- what the handler asks ----------------------------------------------------------
    def lab_ids(self) -> list[str]:
        """The served lab first, then every lab with students in the database."""
        out = [self.default] if self.default is not None else []
        return out + [x for x in self.db.labs() if x not in out]

    def table(self, lab: str | None) -> ClassTable:
        """The class of ``lab`` (default: the served lab, else the database's first)."""
        ids = self.lab_ids()
        if lab is None:
            lab = ids[0] if ids else None
        if lab is None:
            return ClassTable("", "no lab yet", 0, (), (), None)
        if lab not in ids:
            raise ClassDBError(f"unknown lab {lab!r:.80}")
        if lab not in self.labs and lab in shipped_labs():
            try:
                self.labs[lab] = load_lab(lab)
            except LabError:
                self.labs[lab] = None
        return class_table(self.db, lab, self.labs.get(lab))

    def move(self, lab: Any, step: Any) -> int:
        """Move everyone in ``lab`` to the 0-based ``step``; returns the generation."""
        if not isinstance(lab, str) or lab not in self.lab_ids():
            raise ClassDBError(f"unknown lab {lab!r:.80}")
        file = self.labs.get(lab)
        if file is not None and (
            isinstance(step, bool) or not isinstance(step, int) or not 0 <= step < len(file.steps)
        ):
            raise ClassDBError(f"step must be an integer in [0, {len(file.steps) - 1}], got {step!r:.40}")
        return self.db.move_everyone(lab, step)

    def page(self, lab: str | None) -> str:
        """The HTML page, with the current table already in it (escaped)."""
        table = self.table(lab)
        data = table_json(table, self.lab_ids())
        return (
            _PAGE.replace("{{TITLE}}", html.escape(table.title))
            .replace("{{COUNT}}", f"{len(table.rows)} students")
            .replace("{{HEAD}}", _head_html(data))
            .replace("{{ROWS}}", _rows_html(data))
        )


def _head_html(data: dict[str, Any]) -> str:
    cells = ["<th>name</th><th>step</th><th>score</th>"]
    cells += [f"<th>{html.escape(q['id'])}</th>" for q in data["questions"]]
    return "<tr>" + "".join(cells) + "</tr>"


def _rows_html(data: dict[str, Any]) -> str:
    out = []
    n = len(data["questions"])
    for row in data["rows"]:
        cells = [
            f"<td>{html.escape(row['name']) or '<i>(no name)</i>'}</td>",
            f"<td>{row['step'] + 1}</td>",
            f"<td>{row['score']} / {n}</td>",
        ]
        for q in data["questions"]:
            a = row["answers"].get(q["id"])
            if a is None:
                cells.append('<td class="none"></td>')
            else:
                cls = "right" if a["correct"] else "wrong"
                cells.append(f'<td class="{cls}">{html.escape(a["given"])}</td>')
        out.append("<tr>" + "".join(cells) + "</tr>")
    return "\n".join(out)


def _handler(server: TeacherServer) -> type[BaseHTTPRequestHandler]:
    class Handler(_TeacherHandler):
        teacher = server

    return Handler


class _TeacherHandler(BaseHTTPRequestHandler):
    teacher: TeacherServer
    server_version = "rip-dash-teacher"
    sys_version = ""
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:
        log.debug("teacher view: %s", (format % args).replace(self.teacher.token, "TOKEN"))

    def _route(self) -> tuple[str, dict[str, list[str]]] | None:
        """The path after ``/TOKEN``, and the query; None (after a 403) without the token."""
        parts = urlsplit(self.path)
        token, _, rest = parts.path.lstrip("/").partition("/")
        if not hmac.compare_digest(token.encode("utf-8", "replace"), self.teacher.token.encode()):
            self.close_connection = True  # a body, if any, is not read
            self._send(HTTPStatus.FORBIDDEN, b"forbidden\n", "text/plain; charset=utf-8")
            return None
        return rest, parse_qs(parts.query, max_num_fields=10)

    def _send(self, status: HTTPStatus, body: bytes, kind: str, extra: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("X-Frame-Options", "DENY")
        self.send_header(
            "Content-Security-Policy",
            "default-src 'none'; script-src 'self'; style-src 'unsafe-inline'; "
            "connect-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'",
        )
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: HTTPStatus, data: Any) -> None:
        body = json.dumps(data, allow_nan=False).encode()
        self._send(status, body, "application/json")

    def _error(self, exc: Exception) -> None:
        self._json(HTTPStatus.BAD_REQUEST, {"error": " ".join(str(exc).split())})

    def do_GET(self) -> None:
        route = self._route()
        if route is None:
            return
        rest, query = route
        lab = query.get("lab", [None])[0]
        try:
            if rest == "":
                body = self.teacher.page(lab).encode("utf-8")
                self._send(HTTPStatus.OK, body, "text/html; charset=utf-8")
            elif rest == "teacher.js":
                self._send(HTTPStatus.OK, _SCRIPT, "text/javascript; charset=utf-8")
            elif rest == "table.json":
                data = table_json(self.teacher.table(lab), self.teacher.lab_ids())
                self._json(HTTPStatus.OK, data)
            elif rest == "results.csv":
                table = self.teacher.table(lab)
                name = "".join(c if c.isalnum() or c in "-_." else "_" for c in table.lab) or "class"
                self._send(
                    HTTPStatus.OK,
                    table_csv(table).encode("utf-8"),
                    "text/csv; charset=utf-8",
                    {"Content-Disposition": f'attachment; filename="{name}.csv"'},
                )
            else:
                self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain; charset=utf-8")
        except RipDashError as exc:
            self._error(exc)

    do_HEAD = do_GET

    def do_POST(self) -> None:
        route = self._route()
        if route is None:
            return
        if route[0] != "move":
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain; charset=utf-8")
            return
        try:
            length = int(self.headers.get("Content-Length") or "0")
        except ValueError:
            length = -1
        if not 0 < length <= MAX_BODY:
            self.close_connection = True
            self._json(HTTPStatus.BAD_REQUEST, {"error": f"the body must be 1 to {MAX_BODY} bytes of JSON"})
            return
        try:
            data = json.loads(self.rfile.read(length).decode("utf-8"))
            if not isinstance(data, dict):
                raise ValueError("not an object")
        except ValueError:  # UnicodeDecodeError and JSONDecodeError too
            self._json(HTTPStatus.BAD_REQUEST, {"error": 'the body must be JSON {"lab": ID, "step": k}'})
            return
        try:
            generation = self.teacher.move(data.get("lab"), data.get("step"))
        except RipDashError as exc:
            self._error(exc)
            return
        self._json(HTTPStatus.OK, {"generation": generation, "step": data["step"], "lab": data["lab"]})

    def do_PUT(self) -> None:
        if self._route() is not None:
            self._send(HTTPStatus.METHOD_NOT_ALLOWED, b"method not allowed\n", "text/plain; charset=utf-8")

    do_DELETE = do_PATCH = do_PUT


def start_teacher(
    class_db: str | Path, lab: str | None, host: str, port: int, token: str | None = None
) -> TeacherServer:
    """Start the teacher's view (see :class:`TeacherServer`) and return it.

    Raises
    ------
    TeacherError, ClassDBError, LabError
        A port in use, a database that cannot be opened, a lab that does not load.
    """
    return TeacherServer(class_db, lab=lab, host=host, port=port, token=token).start()

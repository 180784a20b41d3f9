"""The pages (Starlette, Jinja2 templates shipped in the package): operator pages open, service pages behind a login.

Every route is read-only on GET; each state-changing request is a POST with the
session's CSRF token and, but for the login itself, a logged-in session.
"""
from __future__ import annotations

import asyncio
import json
import logging
import re
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path
from urllib.parse import quote

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.middleware.sessions import SessionMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, RedirectResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles
from starlette.templating import Jinja2Templates

from scanner.controller.machine import BUSY
from scanner.history import Query
from scanner.web.auth import RateLimiter, Users, new_token, tokens_equal
from scanner.web.devices import BusCounter, LogRing, device_report, frame_png
from scanner.web.words import STATE_WORDS, fault_words

log = logging.getLogger(__name__)

__all__ = ["create_app"]

HERE = Path(__file__).parent
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
KEEPALIVE_S = 15.0


class Live:
    """Fans the controller's state changes out to every open live view (server-sent events)."""

    def __init__(self, service):
        self.service = service
        self._queues: set[asyncio.Queue] = set()
        service.controller.listeners.append(self._changed)

    def snapshot(self) -> dict:
        ctl, st = self.service.controller, self.service.station
        fault_name = next((n for n, v in self.service.map.enums["fault"].items() if v == ctl.error_code), None) \
            if ctl.state == "fault" else None
        what, todo = fault_words(fault_name) if fault_name else ("", "")
        step = st.live
        return {"state": ctl.state, "words": STATE_WORDS.get(ctl.state, ctl.state), "scan_seq": ctl.scan_seq,
                "progress_pct": round(ctl.progress_pct, 1),
                "step": None if step is None else step.index + 1, "steps": None if step is None else step.steps,
                "theta_deg": None if step is None else round(step.theta_deg, 3),
                "fault": fault_name, "fault_what": what, "fault_todo": todo, "fault_detail": ctl.error_message,
                "result": st.result_path.stem if (st.result_path is not None and ctl.state in ("done", "idle")
                                                   and not st.result_path.stem.endswith(".refused")) else None,
                "sent_s": time.time()}

    def _changed(self, _ctl) -> None:
        self._put(self.snapshot())

    def _put(self, item: dict | None) -> None:
        for q in list(self._queues):
            if q.full():  # a slow browser gets the newest state, not a backlog
                q.get_nowait()
            q.put_nowait(item)

    def close(self) -> None:
        """End every open stream (the server is stopping: each browser sees the end and reconnects later)."""
        self._put(None)

    async def events(self, request: Request):
        q: asyncio.Queue = asyncio.Queue(maxsize=4)
        self._queues.add(q)
        try:
            yield _sse(self.snapshot())
            while True:
                try:
                    snap = await asyncio.wait_for(q.get(), KEEPALIVE_S)
                except asyncio.TimeoutError:
                    yield ": keepalive\n\n"  # proxies close idle streams
                    continue
                if snap is None:
                    return
                yield _sse(snap)
        finally:
            self._queues.discard(q)


def _sse(doc: dict) -> str:
    return f"event: state\ndata: {json.dumps(doc)}\n\n"


def _hours(seconds: float | None) -> str:
    return "" if seconds is None else f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


def _num(x, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def create_app(service, clock=time.time) -> Starlette:
    """The web app of a running :class:`~scanner.controller.service.Service` (its station, controller, history).

    ``clock``: wall-clock seconds for session expiry and the login rate limit (the tests pass their own)."""
    cfg = service.station.config
    web = cfg.raw["web"]
    data_dir = service.station.data_dir
    results_dir = data_dir / "results"
    users = Users(cfg.path(web["credentials"]) if web["credentials"] else None)
    limiter = RateLimiter(web["login_attempts_per_min"], clock)
    session_s = web["session_min"] * 60.0
    live = Live(service)
    ring = LogRing()
    logging.getLogger().addHandler(ring)
    bus = None
    notifier = getattr(getattr(service.station.axis, "network", None), "notifier", None)
    if notifier is not None:
        bus = BusCounter()
        notifier.add_listener(bus)
    templates = Jinja2Templates(directory=str(HERE / "templates"))
    templates.env.filters["num"] = _num
    templates.env.filters["dur"] = _hours
    templates.env.globals["station_name"] = cfg.raw["name"]

    def page(request: Request, template: str, status_code: int = 200, **ctx) -> Response:
        ctx.setdefault("user", _user(request))
        ctx["csrf"] = _csrf(request)
        return templates.TemplateResponse(request, template, ctx, status_code=status_code)

    def _csrf(request: Request) -> str:
        token = request.session.get("csrf")
        if not token:
            token = request.session["csrf"] = new_token()
        return token

    def _user(request: Request) -> str | None:
        user, since = request.session.get("user"), request.session.get("login_s")
        if user is None or since is None:
            return None
        if clock() - since > session_s:  # the login has expired: the cookie alone does not keep it
            request.session.pop("user", None)
            return None
        return user

    async def _form(request: Request) -> dict:
        """The POST's form, checked against the session's CSRF token (403 if it does not match)."""
        form = await request.form()
        if not tokens_equal(form.get("csrf"), request.session.get("csrf")):
            raise HTTPException(403, "the form is stale or not from these pages: reload and try again")
        return dict(form)

    def login_required(handler):
        async def wrapped(request: Request):
            if _user(request) is None:
                return RedirectResponse(f"/login?next={quote(request.url.path)}", status_code=303)
            return await handler(request)
        return wrapped

    # -- operator pages ------------------------------------------------------
    async def index(request: Request):
        return RedirectResponse("/machine", status_code=303)

    async def machine(request: Request):
        return page(request, "machine.html", live=live.snapshot(), cameras=list(cfg.raw["cameras"]))

    async def events(request: Request):
        return StreamingResponse(live.events(request), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    async def state_json(request: Request):
        return JSONResponse(live.snapshot())

    frames_png: dict[tuple, bytes] = {}

    async def frame(request: Request):
        cam = request.path_params["camera"]
        step = service.station.live
        if step is None or cam not in step.frames:
            raise HTTPException(404, "no frame of this camera yet")
        key = (service.controller.scan_seq, step.index, cam)
        png = frames_png.get(key)
        if png is None:  # encoded once per step and camera, however many browsers watch (9 ms a 2560x1920 frame)
            line = next((ln for ln in step.lines if ln.camera == cam), None)
            png = await asyncio.to_thread(frame_png, step.frames[cam], None if line is None else line.uv_px)
            if len(frames_png) >= 2 * len(step.frames):  # this step's and the last one's
                frames_png.clear()
            frames_png[key] = png
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})

    def _result_file(name: str, suffix: str = ".json") -> Path:
        if not _NAME.match(name):
            raise HTTPException(404)
        path = results_dir / f"{name}{suffix}"
        if not path.is_file():
            raise HTTPException(404, f"no result {name}")
        return path

    def _result_context(name: str) -> dict:
        doc = json.loads(_result_file(name).read_text())
        row = service.history.by_name(name)
        plots = results_dir / f"{name}.plots"
        images = sorted(p.name for p in plots.glob("*.png")) if plots.is_dir() else []
        chosen, chosen_by = doc.get("selected_strategy"), "selected by the NC"
        if chosen is None and row is not None:  # the NC selected none: its family's default is the one it grinds
            chosen, chosen_by = _family_default(row.profile_number), "the family's default"
        return {"name": name, "doc": doc, "row": row, "images": images, "chosen": chosen, "chosen_by": chosen_by,
                "sections_png": [i for i in images if i.startswith("section_")],
                "has_ply": (results_dir / f"{name}.ply").is_file()}

    def _family_default(profile_number: int) -> str | None:
        from scanner.controller.station import load_family_profile

        path = cfg.family_for(profile_number)
        try:
            return load_family_profile(path).data["strategy"]["default"] if path is not None else None
        except (ValueError, OSError, KeyError):
            return None

    async def result(request: Request):
        ctx = await asyncio.to_thread(_result_context, request.path_params["name"])
        return page(request, "result.html", **ctx)

    async def report(request: Request):
        ctx = await asyncio.to_thread(_result_context, request.path_params["name"])
        return page(request, "report.html", **ctx)

    async def result_json(request: Request):
        name = request.path_params["name"]
        return FileResponse(_result_file(name), media_type="application/json", filename=f"{name}.json")

    async def result_ply(request: Request):
        name = request.path_params["name"]
        return FileResponse(_result_file(name, ".ply"), media_type="application/octet-stream",
                            filename=f"{name}.ply")

    async def result_plot(request: Request):
        name, image = request.path_params["name"], request.path_params["image"]
        if not _NAME.match(image) or not image.endswith(".png"):
            raise HTTPException(404)
        return FileResponse(_result_file(name, f".plots/{image}"), media_type="image/png")

    def _query(request: Request) -> Query:
        p = request.query_params

        def day(key: str, plus: int = 0):
            v = p.get(key) or ""
            try:
                return datetime.strptime(v, "%Y-%m-%d").replace(tzinfo=timezone.utc) + timedelta(days=plus) if v \
                    else None
            except ValueError:
                raise HTTPException(400, f"{key}: a date as YYYY-MM-DD, got {v!r}") from None

        try:
            page_no = max(1, int(p.get("page", "1")))
        except ValueError:
            page_no = 1
        return Query(tool_id=p.get("tool") or None, family=p.get("family") or None, since=day("since"),
                     until=day("until", 1), limit=100, offset=100 * (page_no - 1))

    async def history(request: Request):
        q = _query(request)
        rows, total = await asyncio.to_thread(service.history.search, q)
        return page(request, "history.html", rows=rows, total=total, q=request.query_params,
                    page_no=q.offset // q.limit + 1, pages=max(1, -(-total // q.limit)))

    async def tool(request: Request):
        tool_id = request.path_params["tool_id"]
        rows = await asyncio.to_thread(service.history.tool_series, tool_id)
        return page(request, "tool.html", tool_id=tool_id, rows=rows)

    async def tool_plot(request: Request):
        from scanner.web.plots import plot_tool_series

        rows = await asyncio.to_thread(service.history.tool_series, request.path_params["tool_id"])
        if not rows:
            raise HTTPException(404, "no finished scan of this tool")
        return Response(await asyncio.to_thread(plot_tool_series, rows), media_type="image/png")

    # -- login ---------------------------------------------------------------
    async def login(request: Request):
        nxt = request.query_params.get("next", "/service")
        if request.method == "GET":
            return page(request, "login.html", next=nxt, error=None, configured=users.configured)
        form = await _form(request)
        who = request.client.host if request.client else "?"
        wait_s = limiter.blocked(who)
        if wait_s > 0:
            resp = page(request, "login.html", 429, next=nxt, configured=True,
                        error=f"Too many failed logins: try again in {wait_s:.0f} s.")
            resp.headers["Retry-After"] = str(int(wait_s) + 1)
            return resp
        user, password = form.get("user", ""), form.get("password", "")
        if not await asyncio.to_thread(users.check, user, password):
            limiter.failed(who)
            log.warning("web: failed service login for %r from %s", user, who)
            return page(request, "login.html", 401, next=nxt, configured=users.configured,
                        error="User or password wrong.")
        request.session.clear()  # a new session at login: no fixation
        request.session.update(user=user, login_s=clock(), csrf=new_token())
        log.info("web: %s logged in from %s", user, who)
        target = nxt if nxt.startswith("/") and not nxt.startswith("//") else "/service"
        return RedirectResponse(target, status_code=303)

    async def logout(request: Request):
        await _form(request)
        request.session.clear()
        return RedirectResponse("/machine", status_code=303)

    # -- service pages (login) -------------------------------------------------
    def busy() -> bool:
        return service.controller.state in BUSY

    @login_required
    async def service_home(request: Request):
        report_ = await asyncio.to_thread(device_report, service, bus, busy())
        return page(request, "service.html", devices=report_, live=live.snapshot(), section="devices")

    @login_required
    async def service_profiles(request: Request):
        from scanner.web.profiles import list_profiles, slots

        head_slots = None if busy() else await asyncio.to_thread(slots, service.station.head)
        firmware = ".".join(map(str, service.station.head.identity.firmware_version))
        return page(request, "profiles.html", profiles=list_profiles(), slots=head_slots, busy=busy(), firmware=firmware,
                    outcome=request.session.pop("outcome", None), section="profiles")

    @login_required
    async def service_profile_action(request: Request):
        from scanner.web import profiles

        form = await _form(request)
        action = request.path_params["action"]
        if action != "validate" and busy():
            request.session["outcome"] = ["error", "A scan is running: the head is not flashed now."]
            return RedirectResponse("/service/profiles", status_code=303)
        try:
            if action == "validate":
                text = profiles.validate(form.get("path", ""))
            elif action == "flash":
                text = await asyncio.to_thread(profiles.flash, service.station.head, form.get("path", ""),
                                               form.get("activate") == "on")
            elif action == "activate":
                text = await asyncio.to_thread(profiles.activate, service.station.head, form.get("kind", ""),
                                               form.get("slot", ""))
            else:
                raise HTTPException(404)
            request.session["outcome"] = ["ok", text]
            log.info("web: %s: profile %s: %s", _user(request), action, text)
        except profiles.ProfileActionError as exc:
            request.session["outcome"] = ["error", str(exc)]
        return RedirectResponse("/service/profiles", status_code=303)

    @login_required
    async def service_calibration(request: Request):
        return page(request, "calibration.html", section="calibration", calibration=cfg.raw["calibration"],
                    corner=[(str(f.relative_to(cfg.path("."))) if f.is_relative_to(cfg.path(".")) else str(f),
                             r.step_deg) for f, r in cfg.corner_responses],
                    head=service.station.head.identity)

    @login_required
    async def service_logs(request: Request):
        return page(request, "logs.html", section="logs", lines=ring.lines()[::-1])

    @login_required
    async def service_disk(request: Request):
        import shutil

        from scanner.history.retention import folder_bytes

        probe = data_dir if data_dir.exists() else data_dir.absolute().parent
        du = shutil.disk_usage(probe)
        scans = data_dir / "scans"
        recs = await asyncio.to_thread(lambda: sorted(
            ((p.name, folder_bytes(p)) for p in scans.iterdir() if p.is_dir()), reverse=True) if scans.is_dir()
            else [])
        return page(request, "disk.html", section="disk", du=du, recordings=recs, policy=service.station.retention,
                    data_dir=data_dir.absolute())

    async def not_found(request: Request, exc: HTTPException):
        return page(request, "error.html", exc.status_code, message=exc.detail)

    routes = [
        Route("/", index),
        Route("/machine", machine),
        Route("/machine/events", events),
        Route("/machine/state.json", state_json),
        Route("/machine/frame/{camera}.png", frame),
        Route("/results/{name}", result),
        Route("/results/{name}/report", report),
        Route("/results/{name}/result.json", result_json),
        Route("/results/{name}/cloud.ply", result_ply),
        Route("/results/{name}/plots/{image}", result_plot),
        Route("/history", history),
        Route("/history/tool/{tool_id:path}/plot.png", tool_plot),
        Route("/history/tool/{tool_id:path}", tool),
        Route("/login", login, methods=["GET", "POST"]),
        Route("/logout", logout, methods=["POST"]),
        Route("/service", service_home),
        Route("/service/profiles", service_profiles),
        Route("/service/profiles/{action}", service_profile_action, methods=["POST"]),
        Route("/service/calibration", service_calibration),
        Route("/service/logs", service_logs),
        Route("/service/disk", service_disk),
        Mount("/static", StaticFiles(directory=str(HERE / "static")), name="static"),
    ]
    middleware = [Middleware(SessionMiddleware, secret_key=new_token(), session_cookie="scanhead_session",
                             max_age=int(session_s), same_site="strict", https_only=web["behind_tls"])]
    app = Starlette(routes=routes, middleware=middleware, exception_handlers={HTTPException: not_found})
    app.state.live = live
    app.state.detach = lambda: logging.getLogger().removeHandler(ring)
    return app

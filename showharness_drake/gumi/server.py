"""GUMI's web side: FastAPI on uvicorn. The page (static files shipped in
this package) and its WebSocket, plus the original tool's HTTP API:

    POST /api/step            {"command": "w*3 a g"} (or the string as text/plain); on a
                              rig of several arms `left: w*3 g; right: a` (gumi/keys.py)
    GET  /api/state           the session: step, cap, last unit's outcome, history, and
                              per arm (`arms`) its gripper width and last unit, ...
    GET  /snapshot/<view>     the view's current frame (JPEG)
    POST /api/arm             {"arm": "left"}
    POST /api/episode         {"action": "mark", "success": true} | save | discard | new
    GET  /docs                the OpenAPI page

Every message, from the page or over HTTP, is checked by gumi/messages.py.
Safety: one controlling client at a time (the first page that connects;
others watch until it leaves); bodies (counted as they arrive, whatever the
framing), WebSocket messages and command strings are size limited;
requests from another origin (or another Host, against DNS rebinding) are
refused; with a token (required off loopback) every HTTP and WebSocket
request must carry it (Authorization: Bearer, ?token=, or the cookie the page
gets when opened with ?token=)."""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import itertools
import json
import secrets
import socket
from importlib import resources
from urllib.parse import urlsplit

from fastapi import FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from showharness_drake.gumi.controller import GumiController, GumiError
from showharness_drake.gumi.messages import MessageError, check_message

# Bytes of any request body or WebSocket message, counted as they arrive
# (FastAPI's max_body_size, uvicorn's ws_max_size), whatever the framing.
MAX_BODY = 4096
STEP_TIMEOUT = 300.0                # s an HTTP step may wait for its units
TOKEN_COOKIE = "gumi_token"
EPISODE_ACTIONS = ("mark", "save", "discard", "new")


def static_dir():
    """The page's files, shipped inside the package."""
    return resources.files("showharness_drake.gumi") / "static"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class _Clients:
    """The connected pages; the oldest is in control."""

    def __init__(self):
        self._ids = itertools.count(1)
        self.order: list[int] = []

    def join(self) -> int:
        client = next(self._ids)
        self.order.append(client)
        return client

    def leave(self, client: int) -> None:
        if client in self.order:
            self.order.remove(client)

    @property
    def controller(self) -> int | None:
        return self.order[0] if self.order else None


def create_app(controller: GumiController, token: str | None, bound_host: str):
    allowed_hosts = {"127.0.0.1", "localhost", "::1", bound_host.strip("[]")}
    clients = _Clients()
    static = static_dir()

    def host_ok(headers) -> bool:
        host = headers.get("host", "")
        name = urlsplit(f"//{host}").hostname or ""
        return name in allowed_hosts or bound_host in ("0.0.0.0", "::")

    def origin_ok(headers) -> bool:
        origin = headers.get("origin")
        if origin is None:                        # not a browser page (curl, scripts)
            return headers.get("sec-fetch-site", "same-origin") in ("same-origin", "none")
        return urlsplit(origin).netloc == headers.get("host")

    def token_ok(headers, query, cookies) -> bool:
        if token is None:
            return True
        given = (headers.get("authorization", "").removeprefix("Bearer ").strip()
                 or query.get("token") or cookies.get(TOKEN_COOKIE) or "")
        return secrets.compare_digest(given.encode(), token.encode())

    @contextlib.asynccontextmanager
    async def lifespan(app):
        yield
        # Close the episode folder during uvicorn's graceful shutdown: after it,
        # uvicorn re-raises the signal (SIGTERM's default ends the process).
        await asyncio.to_thread(controller.stop)

    app = FastAPI(title="GUMI", version="1", lifespan=lifespan, max_body_size=MAX_BODY,
                  description="Play the robot from a browser in the semantic action space, "
                              "record demonstrations (showharness gumi).")

    @app.exception_handler(413)
    async def too_large(request: Request, error):
        return _too_large()

    @app.middleware("http")
    async def guard(request: Request, call_next):
        if not host_ok(request.headers):
            return JSONResponse({"detail": "unknown Host header; open the address gumi printed"},
                                status_code=403)
        if not origin_ok(request.headers):
            return JSONResponse({"detail": "cross-origin requests are refused"}, status_code=403)
        if not token_ok(request.headers, request.query_params, request.cookies):
            return JSONResponse({"detail": "this GUMI needs its token: open the URL it printed "
                                           "(?token=...) or send Authorization: Bearer <token>"},
                                status_code=401)
        response = await call_next(request)
        if token is not None and request.query_params.get("token"):
            response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
        return response

    async def run(kind: str, timeout: float = 60.0, **args) -> dict:
        future = controller.submit(kind, **args)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), timeout)
        except GumiError as e:
            raise HTTPException(status_code=409, detail=str(e)) from None

    def check_control(request: Request) -> None:
        holder = clients.controller
        if holder is not None and request.headers.get("x-gumi-client") != str(holder):
            raise HTTPException(status_code=409, detail=(
                f"a browser page (client {holder}) is in control; only it may drive. "
                "Send X-Gumi-Client with its id, or close that page"))

    @app.get("/", include_in_schema=False)
    async def index():
        return FileResponse(str(static / "index.html"), media_type="text/html")

    @app.get("/api/state", summary="The session's state")
    async def state():
        current, _ = controller.snapshot()
        return dict(current, clients=len(clients.order), controller_client=clients.controller)

    async def fields_of(request: Request) -> dict:
        """The JSON object a request carries."""
        try:
            fields = json.loads(await request.body())
        except ValueError as e:               # not JSON, or not UTF-8
            raise HTTPException(status_code=400, detail=f"the body is not JSON: {e}") from None
        if not isinstance(fields, dict):
            raise HTTPException(status_code=422, detail="send a JSON object")
        return fields

    async def carry_out(kind, fields: dict) -> dict:
        """Check the message (as the WebSocket does), then run it."""
        try:
            command, args = check_message(kind, fields, controller.arms)
        except MessageError as e:
            raise HTTPException(status_code=422, detail=str(e)) from None
        return await run(command, timeout=STEP_TIMEOUT, **args)

    @app.post("/api/step", summary="Execute a chunk of units such as 'w*3 a g'")
    async def step(request: Request):
        check_control(request)
        if request.headers.get("content-type", "").startswith("application/json"):
            return await carry_out("step", await fields_of(request))
        # The original tool posts the bare string.
        return await carry_out("step", {"command": (await request.body()).decode(errors="replace")})

    @app.post("/api/arm", summary="Select the arm unaddressed units go to (rigs of several arms)")
    async def select_arm(request: Request):
        check_control(request)
        return await carry_out("arm", await fields_of(request))

    @app.post("/api/episode", summary="mark (success true/false/null), save, discard or new (seed)")
    async def episode(request: Request):
        check_control(request)
        fields = await fields_of(request)
        action = fields.pop("action", None)
        if not isinstance(action, str) or action not in EPISODE_ACTIONS:
            raise HTTPException(status_code=422, detail=(
                f"action must be one of {', '.join(EPISODE_ACTIONS)}, got {action!r}"))
        return await carry_out(action, fields)

    @app.get("/snapshot/{view}", summary="The view's current frame (JPEG)",
             response_class=Response)
    async def snapshot(view: str):
        _, jpegs = controller.snapshot()
        if view not in controller.views:
            raise HTTPException(status_code=404, detail=(
                f"unknown view {view!r}; the views are {', '.join(controller.views)}"))
        return Response(jpegs[view], media_type="image/jpeg")

    app.mount("/static", StaticFiles(directory=str(static)), name="static")

    @app.websocket("/ws")
    async def live(ws: WebSocket):
        if not (host_ok(ws.headers) and origin_ok(ws.headers)
                and token_ok(ws.headers, ws.query_params, ws.cookies)):
            await ws.close(code=1008)
            return
        await ws.accept()
        client = clients.join()
        controller.page_connected()
        loop = asyncio.get_running_loop()
        changed = asyncio.Event()
        notify = lambda: loop.call_soon_threadsafe(changed.set)
        controller.subscribe(notify)
        changed.set()
        sender = asyncio.create_task(_send_updates(ws, controller, clients, client, changed))
        try:
            await ws.send_json({"type": "hello", "client": client, "views": controller.views,
                                "arms": list(controller.arms)})
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                reply = _handle_message(message.get("text"), client, clients, controller)
                if reply is not None:
                    await ws.send_json(reply)
                changed.set()
        except WebSocketDisconnect:
            pass
        finally:
            sender.cancel()
            controller.unsubscribe(notify)
            clients.leave(client)
            controller.notify()             # the others learn who is in control now

    return app


async def _send_updates(ws, controller, clients, client, changed):
    last_frame = None
    try:
        while True:
            await changed.wait()
            changed.clear()
            state, jpegs = controller.snapshot()
            await ws.send_json(dict(state, type="state", client=client,
                                    controller=clients.controller == client,
                                    clients=len(clients.order)))
            if state.get("frame") != last_frame:
                last_frame = state.get("frame")
                for index, view in enumerate(controller.views):
                    if view in jpegs:
                        await ws.send_bytes(bytes([index]) + jpegs[view])
    except Exception:
        return                                      # the page went away


def _handle_message(text: str | None, client: int, clients: _Clients, controller) -> dict | None:
    """A page's message (uvicorn closed the socket already if it was over
    MAX_BODY), checked as its HTTP route checks it, then queued."""
    try:
        fields = json.loads(text) if text is not None else None
    except json.JSONDecodeError:
        fields = None
    if not isinstance(fields, dict) or "type" not in fields:
        return {"type": "error", "message": 'send JSON such as {"type": "step", "command": "w"}'}
    if clients.controller != client:
        return {"type": "error", "message": "another page is in control; you are watching"}
    try:
        command, args = check_message(fields.pop("type"), fields, controller.arms)
    except MessageError as e:
        return {"type": "error", "message": str(e)}
    future = controller.submit(command, **args)
    # Errors the sim thread finds (a unit after the end, a bad step size) come
    # back as the state's `error`; a page never waits for a unit to finish.
    future.add_done_callback(lambda f: f.exception())
    return None


def limited_bodies(app):
    """`app` (whose FastAPI counts the body bytes as they arrive, refusing past
    MAX_BODY) refusing a declared Content-Length over MAX_BODY before it runs,
    and closing the connection after a response to a request whose body it
    did not read to the end (a 413, a 404, a 405): kept alive, uvicorn would
    go on reading (and dropping) the rest of the upload, however long."""
    async def limited(scope, receive, send):
        if scope["type"] != "http":
            return await app(scope, receive, send)
        headers = dict(scope["headers"])
        length = headers.get(b"content-length", b"0")
        unread = b"transfer-encoding" in headers or length != b"0"

        async def receive_noting():
            nonlocal unread
            message = await receive()
            if message["type"] != "http.request" or not message.get("more_body", False):
                unread = False
            return message

        async def send_closing(message):
            if message["type"] == "http.response.start" and unread:
                message = dict(message, headers=[*message.get("headers", ()),
                                                 (b"connection", b"close")])
            await send(message)
        if length.isdigit() and int(length) > MAX_BODY:
            return await _too_large()(scope, receive, send_closing)
        await app(scope, receive_noting, send_closing)
    return limited


def _too_large() -> JSONResponse:
    return JSONResponse({"detail": f"request body over {MAX_BODY} bytes"}, status_code=413)


def bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host.strip("[]"), port))
    sock.listen(64)
    sock.setblocking(False)
    return sock


def serve(controller: GumiController, host: str, port: int, token: str | None, on_ready) -> None:
    """Serve until a stop signal, which this raises (KeyboardInterrupt) once
    uvicorn has shut down; `on_ready(url)` once listening.

    uvicorn runs in a thread of its own, so that the main thread keeps the
    process's own signal handling (interrupts.py): in the main thread uvicorn
    takes the signals over while it runs and replays them when it ends, out of
    reach of the held stop that lets a second Ctrl-C wait for the cleanup."""
    import threading
    import time

    import uvicorn

    app = create_app(controller, token, host)
    sock = bind(host, port)
    actual = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{actual}/" + (f"?token={token}" if token else "")
    config = uvicorn.Config(limited_bodies(app), log_level="warning", ws_max_size=MAX_BODY,
                            timeout_graceful_shutdown=3)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="gumi-http",
                              daemon=True)
    thread.start()
    on_ready(url)
    try:
        while thread.is_alive():
            thread.join(0.5)
    except KeyboardInterrupt as stop:
        controller.stop_reason = stop
        server.should_exit = True
        deadline = time.monotonic() + config.timeout_graceful_shutdown + 5
        while thread.is_alive() and time.monotonic() < deadline:
            thread.join(0.2)        # short waits: see GumiController.stop
        raise
    raise RuntimeError("the GUMI web server stopped on its own (see the messages above)")

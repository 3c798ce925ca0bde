"""The viewer's web side: FastAPI on uvicorn, read-only, on 127.0.0.1.

    GET /                               the page (static files shipped in this package)
    GET /api/episodes                   the episode folders below the served folder
    GET /api/episode?path=REL           one episode: its steps, rows, calls (content.py)
    GET /api/frame?path=REL&row=N&view=V   the view's frame before row N's unit (PNG)
    GET /api/frame?path=REL&view=V&final=1 the view when the episode ended

There is no route that writes. REL is relative to the served folder and is
refused (403) when it leads out of it; a frame is the file the row names,
reached through the episode reader, which keeps it inside the episode.
Requests whose Host is not this machine's loopback name are refused, so a
web page elsewhere cannot read episodes through DNS rebinding.
"""

from __future__ import annotations

import socket
import threading
import time
from importlib import resources
from pathlib import Path
from urllib.parse import urlsplit

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from showharness_drake.data.episode_files import EpisodeError
from showharness_drake.data.episodes import NotAnEpisodeError
from showharness_drake.viewer.content import (EpisodeCache, OutsideRoot, episode_folder,
                                              episode_page, listing)

HOST = "127.0.0.1"
LOOPBACK_NAMES = {"127.0.0.1", "localhost", "::1"}


def static_dir():
    return resources.files("showharness_drake.viewer") / "static"


def create_app(root: Path) -> FastAPI:
    root = Path(root)
    static = static_dir()
    episodes = EpisodeCache()
    app = FastAPI(title="showharness view", version="1", docs_url=None, redoc_url=None,
                  openapi_url=None)

    @app.middleware("http")
    async def loopback_only(request: Request, call_next):
        name = urlsplit(f"//{request.headers.get('host', '')}").hostname or ""
        if name not in LOOPBACK_NAMES:
            return JSONResponse({"detail": "unknown Host header; open the address the viewer "
                                           "printed"}, status_code=403)
        return await call_next(request)

    def episode_at(path: str):
        try:
            return episodes.get(episode_folder(root, path))
        except OutsideRoot as e:
            raise HTTPException(status_code=403, detail=str(e)) from None
        except NotAnEpisodeError as e:
            raise HTTPException(status_code=404, detail=str(e)) from None
        except EpisodeError as e:           # a damaged episode: the reader says where
            raise HTTPException(status_code=422, detail=str(e)) from None

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(str(static / "index.html"), media_type="text/html")

    @app.get("/api/episodes")
    def folders():
        return {"root": str(root), "episodes": listing(root)}

    @app.get("/api/episode")
    def episode(path: str = ""):
        shown = episode_at(path)
        try:
            return dict(episode_page(shown), path=path.rstrip("/"))
        except EpisodeError as e:           # calls.jsonl or events.jsonl damaged
            raise HTTPException(status_code=422, detail=str(e)) from None

    @app.get("/api/frame")
    def frame(view: str, path: str = "", row: int | None = None, final: bool = False):
        shown = episode_at(path)
        if view not in shown.views:
            raise HTTPException(status_code=404, detail=(
                f"unknown view {view!r}; the episode's views are {', '.join(shown.views)}"))
        try:
            if final:
                file = shown.final_frame_path(view)
                if file is None:
                    raise EpisodeError(f"{shown.path} has no final frame of view {view!r} "
                                       "(the run stopped before its end)")
            elif row is None or not 0 <= row < len(shown.steps):
                raise EpisodeError(f"row must be 0..{len(shown.steps) - 1}, got {row}")
            else:
                file = shown.frame_path(row, view)
        except EpisodeError as e:
            raise HTTPException(status_code=404, detail=str(e)) from None
        return FileResponse(str(file), media_type="image/png")

    app.mount("/static", StaticFiles(directory=str(static)), name="static")
    return app


def bind(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((HOST, port))
    sock.listen(64)
    sock.setblocking(False)
    return sock


def serve(root: Path, port: int, on_ready) -> None:
    """Serve `root` until a stop signal, which this raises (KeyboardInterrupt)
    once uvicorn has shut down; `on_ready(url)` once listening. An OSError
    when the port cannot be bound.

    uvicorn runs in a thread, so that the main thread keeps the process's own
    signal handling (interrupts.py), as GUMI does (gumi/server.py)."""
    import uvicorn

    sock = bind(port)
    url = f"http://{HOST}:{sock.getsockname()[1]}/"
    config = uvicorn.Config(create_app(root), log_level="warning", timeout_graceful_shutdown=2)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]},
                              name="viewer-http", daemon=True)
    thread.start()
    while not server.started and thread.is_alive():
        time.sleep(0.05)
    on_ready(url)
    try:
        while thread.is_alive():
            thread.join(0.5)
    except KeyboardInterrupt:
        server.should_exit = True
        thread.join(config.timeout_graceful_shutdown + 3)
        raise
    raise RuntimeError("the viewer's web server stopped on its own (see the messages above)")

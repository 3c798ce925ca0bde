"""`showharness view`: look at an episode (or every episode of a run) in the browser."""

from __future__ import annotations

import contextlib
import sys
import threading
from pathlib import Path

DEFAULT_PORT = 8766        # beside GUMI's 8765: both may run at once


def add_parser(sub) -> None:
    vi = sub.add_parser("view", help="look at an episode, or a run's episodes, in the browser",
                        description="Serve a read-only page on 127.0.0.1: scrub an episode's "
                                    "steps (slider or arrow keys) and see every view's frame "
                                    "with the row (unit, status, applied and measured move), "
                                    "the reasoning and the model calls of that step. PATH is an "
                                    "episode folder, or a folder holding episode folders (an "
                                    "eval run, a dataset, GUMI's --out): then a list of them.")
    vi.add_argument("path", metavar="PATH", help="an episode folder, or a folder of them")
    vi.add_argument("--port", type=int, default=DEFAULT_PORT, help="port (0: any free one)")
    vi.add_argument("--no-open", action="store_true",
                    help="print the URL only (without a display the browser is never opened)")
    vi.set_defaults(func=cmd_view)


def cmd_view(args) -> int:
    from showharness_drake import interrupts
    from showharness_drake.data.episode_files import EpisodeError
    from showharness_drake.data.episodes import is_episode, read_metadata

    try:
        from showharness_drake.viewer.content import listing
        from showharness_drake.viewer.server import serve
    except ImportError as e:
        from showharness_drake.extras import install_hint
        print(f"error: view needs FastAPI and uvicorn ({e}); {install_hint('gumi')}",
              file=sys.stderr)
        return 2
    root = Path(args.path)
    if not root.is_dir():
        print(f"error: PATH {root} is not a folder", file=sys.stderr)
        return 2
    try:
        if is_episode(root):
            read_metadata(root)
        elif not listing(root):
            raise EpisodeError(f"{root} is not an episode folder and holds none (an episode "
                               "folder has metadata.json and steps.jsonl)")
    except EpisodeError as e:
        print(f"error: PATH {e}", file=sys.stderr)
        return 2
    if not 0 <= args.port <= 65535:
        print(f"error: --port must be 0..65535, got {args.port}", file=sys.stderr)
        return 2

    def ready(url: str) -> None:
        print(f"view: open {url}  ({root}; Ctrl-C to stop)", flush=True)
        if not args.no_open:
            _open_in_a_browser(url)
    try:
        serve(root.resolve(), args.port, ready)
    except OSError as e:
        print(f"error: --port {args.port}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as stop:
        with contextlib.suppress(OSError):      # after SIGHUP the terminal may be gone
            print("view stopped", flush=True)
        status = interrupts.exit_status(stop)
        return 0 if status == 128 + 2 else status
    return 0


def _open_in_a_browser(url: str) -> None:
    """A graphical browser, where there is one, in the background. Never a
    text browser (it would take the terminal over) and never an error: a
    headless machine or an SSH session shows the URL only."""
    import os
    import webbrowser

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        return
    try:
        browser = webbrowser.get()
    except webbrowser.Error:
        return
    if type(browser) is webbrowser.GenericBrowser:     # lynx, w3m, www-browser
        return
    threading.Thread(target=lambda: _quietly(browser.open, url), daemon=True).start()


def _quietly(call, *args) -> None:
    with contextlib.suppress(Exception):
        call(*args)

"""What a real `showharness gumi` process refuses, over its real socket on
127.0.0.1: bodies and WebSocket messages over its limit, whatever their
framing (the bytes received are counted, not the Content-Length); bad fields,
refused alike by HTTP and the WebSocket without changing anything; and the
stop signals, which close the open episode and exit 128 + N."""

import json
import signal
import socket
import threading
from urllib.parse import urlsplit

import cv2
import httpx
import pytest

pytest.importorskip("fastapi", reason='GUMI needs pip install -e ".[gumi]"')

from showharness_drake.data.episodes import read_episode  # noqa: E402
from showharness_drake.gumi.messages import MAX_SEED  # noqa: E402

from gumi_helpers import gumi_process  # noqa: E402
from websockets.exceptions import ConnectionClosedError  # noqa: E402
from websockets.sync.client import connect as ws_connect  # noqa: E402

MB = 1 << 20
UPLOAD = 50 * MB            # what each oversized request tries to send
GROWTH = 30                 # MB the server may grow by over all of them


@pytest.fixture(scope="module")
def gumi(tmp_path_factory):
    out = tmp_path_factory.mktemp("gumi_limits")
    with gumi_process(out, "--seed", "3", "--rate", "4") as (url, _, proc):
        yield url, proc


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        line = next(line for line in f if line.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024


def _upload(url: str, method: str, path: str, total: int, length: int | None = None,
            piece: bytes = b" " * 65536):
    """Send `total` bytes of body in pieces, chunked (`length` None) or after
    a Content-Length of `length`, reading the reply meanwhile. (The status
    line, the bytes sent before the server stopped reading.)"""
    port = urlsplit(url).port
    sock = socket.create_connection(("127.0.0.1", port), timeout=60)
    framing = (f"Content-Length: {length}" if length is not None
               else "Transfer-Encoding: chunked")
    sock.sendall(f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
                 f"Content-Type: application/json\r\nConnection: close\r\n{framing}\r\n\r\n"
                 .encode())
    frame = piece if length is not None else b"%x\r\n%s\r\n" % (len(piece), piece)
    reply = bytearray()

    def read():
        try:
            while data := sock.recv(65536):
                reply.extend(data)
        except OSError:
            pass
    reader = threading.Thread(target=read)
    reader.start()
    sent = 0
    try:
        while sent < total:
            sock.sendall(frame)
            sent += len(piece)
        if length is None:
            sock.sendall(b"0\r\n\r\n")
    except OSError:                 # the server closed the connection: it stopped reading
        pass
    reader.join(60)
    sock.close()
    return bytes(reply).split(b"\r\n", 1)[0].decode(), sent


def test_oversized_bodies_are_refused_whatever_the_framing(gumi):
    url, proc = gumi
    before = _rss_mb(proc.pid)
    # Chunked (no length at all) to every route and method: each POST route
    # refuses it with 413 once past 4096 bytes; the others answer without
    # reading it; every one closes the connection instead of reading 50 MB.
    for method, path, status in (("POST", "/api/episode", 413), ("POST", "/api/step", 413),
                                 ("POST", "/api/arm", 413), ("POST", "/api/state", 405),
                                 ("PUT", "/api/episode", 405), ("GET", "/api/state", 200),
                                 ("POST", "/snapshot/wrist", 405), ("POST", "/nowhere", 404),
                                 ("POST", "/static/app.js", 405), ("POST", "/ws", 404)):
        line, sent = _upload(url, method, path, UPLOAD)
        assert line.split()[1] == str(status), (method, path, line)
        assert sent < UPLOAD / 2, (method, path, "the server read the whole upload")
    # A Content-Length that lies low: the ten bytes are the body (not JSON);
    # what follows is dropped unparsed until the connection closes.
    line, _ = _upload(url, "POST", "/api/episode", UPLOAD, length=10)
    assert line.split()[1] == "400"
    # One that lies high, or is honest about a body over the limit.
    for length in (10 * MB, 10 ** 12):
        line, sent = _upload(url, "POST", "/api/episode", MB, length=length)
        assert line.split()[1] == "413", line
    grown = _rss_mb(proc.pid) - before
    assert grown < GROWTH, f"the server grew by {grown:.0f} MB"
    # A body within the limit still goes, chunked too; the episode is untouched.
    state = httpx.get(url + "api/state").json()
    line, _ = _upload(url, "POST", "/api/step", 1, piece=b'{"command": "jump"}')
    assert line.split()[1] == "422"                   # read, checked, refused: no such unit
    too_big = httpx.post(url + "api/step", json={"command": "w", "pad": "x" * 5000})
    assert too_big.status_code == 413 and "4096 bytes" in too_big.json()["detail"]
    after = httpx.get(url + "api/state").json()
    assert (after["episode"], after["step"], after["running"]) == \
        (state["episode"], state["step"], True)


def test_a_websocket_message_over_the_limit_closes_that_socket_only(gumi):
    url, proc = gumi
    socket_url = url.replace("http://", "ws://") + "ws"
    before = _rss_mb(proc.pid)
    for message in ("x" * 5000, b"\0" * (8 * MB), ["x" * 1024] * 8):   # text, binary, fragments
        with ws_connect(socket_url, open_timeout=10, max_size=None) as ws:
            assert json.loads(ws.recv(timeout=10))["type"] == "hello"
            with pytest.raises(ConnectionClosedError) as closed:
                ws.send(message)
                while True:
                    ws.recv(timeout=30)
            # Message too big. The server closes as soon as it reads the 8 MB
            # frame's header, so that send may break before its close frame is read.
            received = closed.value.rcvd
            assert (received.code == 1009 if received is not None
                    else isinstance(message, bytes)), closed.value
    assert _rss_mb(proc.pid) - before < GROWTH
    with ws_connect(socket_url, open_timeout=10) as ws:      # the server goes on serving
        assert json.loads(ws.recv(timeout=10))["type"] == "hello"
    assert httpx.get(url + "api/state").json()["running"]


# (kind, fields): what each message's fields must not be. Every one is refused
# on both paths with the same words, and changes nothing.
BAD_MESSAGES = [
    *[("step", {"command": bad}) for bad in (5, None, True, ["w"], {"w": 1}, "", "jump",
                                            "w " * 300, "w*0")],
    ("step", {}), ("step", {"command": "w", "speed": 2}),
    *[("arm", {"arm": bad}) for bad in ("middle", 1, None, True, [], "")],
    *[("mark", {"success": bad}) for bad in ("false", "true", "yes", 0, 1, [], {})],
    ("mark", {}),
    *[("new", {"seed": bad}) for bad in ("3", "x", -1, MAX_SEED + 1, 10 ** 30, 3.0, 3.5,
                                         True, False, [], {})],
    ("new", {"sed": 4}), ("discard", {"seed": 1}), ("save", {"success": True}),
]
# Messages only the page sends (no HTTP route does the same).
BAD_PAGE_MESSAGES = [
    *[("step_size", {"value": bad}) for bad in ("huge", "0.01", 0, 0.5, -0.01, 1e999, True,
                                                None, [])],
    *[("mode", {"mode": bad}) for bad in ("drive", "", 1, None, True, ["policy"])],
    ("teleport", {}), (7, {}), (None, {}), (["step"], {"command": "w"}),
]
UNCHANGED = ("episode", "seed", "step", "running", "executing", "queued", "mode", "arm",
             "step_size", "mark", "outcome")


def _http(url, client, kind, fields):
    route = {"step": "api/step", "arm": "api/arm"}.get(kind)
    body = fields if route else dict(fields, action=kind)
    response = httpx.post(url + (route or "api/episode"), json=body, timeout=60,
                          headers={"X-Gumi-Client": str(client)})
    return response.status_code, response.json()["detail"]


def _error_reply(ws) -> str:
    while True:
        message = ws.recv(timeout=10)
        if isinstance(message, str) and json.loads(message)["type"] == "error":
            return json.loads(message)["message"]


def _settled(url, client, arm) -> dict:
    """The state once every queued command ran: a command over HTTP (no
    change) waits behind anything the page's messages queued."""
    httpx.post(url + "api/arm", json={"arm": arm}, headers={"X-Gumi-Client": str(client)},
               timeout=60).raise_for_status()
    state = httpx.get(url + "api/state").json()
    return {key: state[key] for key in UNCHANGED}


def test_both_paths_refuse_the_same_bad_fields_and_change_nothing(gumi):
    url, _ = gumi
    with ws_connect(url.replace("http://", "ws://") + "ws", open_timeout=10) as ws:
        client = json.loads(ws.recv(timeout=10))["client"]
        arm = httpx.get(url + "api/state").json()["arm"]
        httpx.post(url + "api/step", json={"command": "q"}, timeout=60,
                   headers={"X-Gumi-Client": str(client)}).raise_for_status()
        state = _settled(url, client, arm)
        assert state["running"] and state["step"] >= 1
        for kind, fields in BAD_MESSAGES + BAD_PAGE_MESSAGES:
            ws.send(json.dumps(dict(fields, type=kind)))
            said = _error_reply(ws)
            if (kind, fields) in BAD_MESSAGES:
                status, detail = _http(url, client, kind, fields)
                assert (status, detail) == (422, said), (kind, fields)
            assert _settled(url, client, arm) == state, (kind, fields, said)
        # The episode is still open and recording.
        after = httpx.post(url + "api/step", json={"command": "e"}, timeout=60,
                           headers={"X-Gumi-Client": str(client)}).json()
    assert after["episode"] == state["episode"] and after["step"] == state["step"] + 1
    assert read_episode(after["episode"]).tokens[-1] == "MV_DOWN"


def test_good_fields_mean_the_same_on_both_paths(gumi):
    """A null success saves without a mark; a seed up to MAX_SEED starts
    that episode; the same over HTTP as from the page."""
    url, _ = gumi
    new = httpx.post(url + "api/episode", json={"action": "new", "seed": MAX_SEED},
                     timeout=60).json()
    assert new["seed"] == MAX_SEED and new["running"] and new["step"] == 0
    saved = httpx.post(url + "api/episode", json={"action": "mark", "success": None},
                       timeout=120).json()
    assert saved["outcome"]["reason"] == "done" and saved["mark"] == {"success": None}
    assert "mark" not in read_episode(saved["episode"]).metadata
    with ws_connect(url.replace("http://", "ws://") + "ws", open_timeout=10) as ws:
        json.loads(ws.recv(timeout=10))
        ws.send(json.dumps({"type": "new", "seed": 0}))
        while True:
            state = json.loads(next(m for m in iter(lambda: ws.recv(timeout=60), None)
                                    if isinstance(m, str)))
            if state.get("seed") == 0 and state.get("running"):
                break
    assert state["episode"] != saved["episode"]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_stop_signals_close_the_episode_and_exit_128_plus_n(tmp_path, signum):
    with gumi_process(tmp_path, "--rate", "4", stop=signum, status=128 + signum) as (url, lines, _):
        state = httpx.post(url + "api/step", json={"command": "q e"}, timeout=60).json()
    # gumi_process sent the signal and checked the exit status.
    assert "Traceback" not in "".join(lines)
    episode = read_episode(state["episode"])
    assert episode.status == "interrupted" and episode.tokens == ["MV_UP", "MV_DOWN"]
    result = episode.metadata["result"]
    assert result["reason"] == "interrupted" and signal.Signals(signum).name in result["detail"]
    video = cv2.VideoCapture(str(episode.path / "video.mp4"))
    assert video.read()[0], "the video was not finalized"

"""Real HTTP servers on 127.0.0.1 that speak the providers' wire formats.

    with FakeOpenAIServer(lambda req: "MV_FWD") as server:
        profile = BackendProfile(provider="vllm", base_url=server.base_url, model="m")
        ...
        server.requests[-1].json        # what the backend sent

Each server takes `responder(request_json) -> str`, the assistant text to
answer with, and answers in its format (OpenAI Chat Completions, Gemini
generateContent, Anthropic Messages) with realistic usage fields. Faults are
scripted ahead of the normal answers, one per request, in order:

    server.fail_next(429, headers={"Retry-After": "2"})
    server.fail_next(500)
    server.delay_next(1.0)          # answer late (provokes a client timeout)
    server.malformed_next()         # HTTP 200 whose body is not JSON
    server.huge_next(50_000_000)    # a normal answer whose text is 50 MB (made as it is sent)
    server.drip_next(0.02)          # a normal answer, one byte every 20 ms

Give `api_key=` to make the server check the key in the provider's header
(401/403/400 like the real thing). A request's structured-decoding schema is
checked by the provider's rules (fake_structured.py); `reject_schema=True`
plays a server without structured outputs (HTTP 400 naming the field),
`require_schema=True` refuses a request without a schema. `FakeX.request_text(json)` is the prompt
text of a request in that format, `FakeX.request_images(json)` its JPEGs and
`FakeX.request_views(json)` the view names the harness labelled them with.
"""

from __future__ import annotations

import base64
import collections
import dataclasses
import itertools
import json
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Callable

import fake_structured

Responder = Callable[[dict], str]


def _tokens(text: str) -> int:
    """A rough token count (4 characters a token), at least 1."""
    return max(1, len(text) // 4)


@dataclasses.dataclass
class RecordedRequest:
    method: str
    path: str
    headers: dict[str, str]      # lower-case names
    json: dict | None
    body: bytes

    # Dict-style access too: request["path"], request["json"], request.get("headers").
    def __getitem__(self, name: str):
        if name not in ("method", "path", "headers", "json", "body"):
            raise KeyError(name)
        return getattr(self, name)

    def get(self, name: str, default=None):
        try:
            return self[name]
        except KeyError:
            return default


def _last_user_text(request_json: dict) -> str:
    """The last text part of the last user message (OpenAI and Anthropic share
    this shape: a string, or a list of typed parts)."""
    users = [m for m in request_json.get("messages", []) if m.get("role") == "user"]
    if not users:
        return ""
    content = users[-1].get("content")
    if isinstance(content, str):
        return content
    texts = [p.get("text", "") for p in content or [] if p.get("type") == "text"]
    return texts[-1] if texts else ""


_VIEW_LABEL = re.compile(r"^Image '(.+)':$")


def _views_of(texts) -> list[str]:
    """The view names of the `Image '<view>':` labels among a request's text parts, in order."""
    return [m.group(1) for t in texts if isinstance(t, str) and (m := _VIEW_LABEL.match(t))]


class _QuietServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def handle_error(self, request, client_address):
        pass  # a client that hung up on a delayed answer is expected


class FakeProviderServer:
    """Shared machinery; subclasses supply the wire format."""

    api_prefix = "/v1"
    provider_name = "fake"

    def __init__(self, responder: Responder | None = None, *, api_key: str | None = None,
                 thinking_text: str | None = None, reject_schema: bool = False,
                 require_schema: bool = False):
        self.responder: Responder = responder or (lambda request: "OK")
        self.api_key = api_key
        self.reject_schema, self.require_schema = reject_schema, require_schema
        self.thinking_text = thinking_text
        self.requests: list[RecordedRequest] = []
        self._faults: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._server = _QuietServer(("127.0.0.1", 0), self._handler_class())
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        kwargs={"poll_interval": 0.02}, daemon=True)
        self._thread.start()
        self._closed = False
        self.bytes_sent = 0                 # by huge_next and drip_next answers
        self.shaped_done = threading.Event()  # a huge or dripped answer ended (sent or cut)
        self.shaped_cut = False             # ... because the client hung up before the end

    # -- public -------------------------------------------------------------

    @property
    def port(self) -> int:
        return self._server.server_address[1]

    @property
    def root_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def base_url(self) -> str:
        return self.root_url + self.api_prefix

    @property
    def request_count(self) -> int:
        with self._lock:
            return len(self.requests)

    @property
    def last_request(self) -> RecordedRequest:
        with self._lock:
            return self.requests[-1]

    def fail_next(self, status: int, body=None, headers: dict | None = None) -> None:
        """Answer the next request with `status` (body: dict -> JSON, str/bytes as is,
        None -> the provider's usual error JSON) and extra headers."""
        with self._lock:
            self._faults.append(("fail", int(status), body, dict(headers or {})))

    def delay_next(self, seconds: float) -> None:
        """Sleep `seconds` before answering the next request (normally)."""
        with self._lock:
            self._faults.append(("delay", float(seconds)))

    def malformed_next(self) -> None:
        """Answer the next request with HTTP 200 and a body that is not JSON."""
        with self._lock:
            self._faults.append(("malformed",))

    def huge_next(self, n_bytes: int, chunked: bool = False) -> None:
        """Answer the next request normally but with an assistant text of
        `n_bytes` bytes, generated in 64 KiB pieces as it is sent; chunked=True
        sends no Content-Length (chunked transfer encoding)."""
        with self._lock:
            self._faults.append(("huge", int(n_bytes), bool(chunked)))

    def drip_next(self, seconds_per_byte: float, headers_too: bool = False) -> None:
        """Send the next (normal) answer one byte at a time, `seconds_per_byte`
        apart: the body, or with headers_too the whole response from the status line."""
        with self._lock:
            self._faults.append(("drip", float(seconds_per_byte), bool(headers_too)))

    def reset(self) -> None:
        with self._lock:
            self.requests.clear()
            self._faults.clear()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._server.shutdown()
            self._server.server_close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- hooks for the formats -----------------------------------------------

    def matches(self, path: str) -> bool:
        raise NotImplementedError

    def check_auth(self, headers: dict[str, str], request: dict) -> tuple[int, str] | None:
        """(status, message) when the request must be refused, else None."""
        return None

    def error_body(self, status: int, message: str) -> dict:
        raise NotImplementedError

    def schema_problem(self, request: dict) -> str | None:
        """The HTTP 400 message the provider gives this request's schema, or None."""
        return None

    def success_body(self, path: str, request: dict, text: str) -> dict:
        raise NotImplementedError

    @staticmethod
    def request_text(request_json: dict) -> str:
        raise NotImplementedError

    @staticmethod
    def request_images(request_json: dict) -> list[bytes]:
        raise NotImplementedError

    @staticmethod
    def request_views(request_json: dict) -> list[str]:
        raise NotImplementedError

    def prompt_tokens(self, request: dict) -> int:
        text = self.request_text(request)
        n_images = len(self.request_images(request))
        return _tokens(json.dumps(request.get("system", ""))) + _tokens(text) + 258 * n_images

    # -- the HTTP side ---------------------------------------------------------

    def _next_fault(self):
        with self._lock:
            return self._faults.popleft() if self._faults else None

    def _handler_class(self):
        fake = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            disable_nagle_algorithm = True   # no 40 ms delayed-ACK stalls

            def log_message(self, *args):
                pass

            def _send(self, status: int, payload, headers: dict | None = None,
                      content_type: str = "application/json"):
                if isinstance(payload, (dict, list)):
                    data = json.dumps(payload).encode()
                elif isinstance(payload, str):
                    data = payload.encode()
                else:
                    data = bytes(payload or b"")
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", content_type)
                    self.send_header("Content-Length", str(len(data)))
                    for k, v in (headers or {}).items():
                        self.send_header(k, str(v))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def _send_huge(self, parsed: dict, n_bytes: int, chunked: bool):
                # The answer text is a mark, replaced by n_bytes of "x" on the way out.
                mark = "\u0000HUGE\u0000"
                success = fake.success_body(self.path, parsed, mark)
                head, tail = json.dumps(success).split(json.dumps(mark)[1:-1])
                head, tail = head.encode(), tail.encode()
                pieces = itertools.chain([head], _pieces(n_bytes), [tail])
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                if chunked:
                    self.send_header("Transfer-Encoding", "chunked")
                else:
                    self.send_header("Content-Length", str(len(head) + n_bytes + len(tail)))
                self.end_headers()
                self._stream(pieces, chunked)

            def _stream(self, pieces, chunked: bool):
                try:
                    for piece in pieces:
                        framed = b"%x\r\n%s\r\n" % (len(piece), piece) if chunked else piece
                        self.wfile.write(framed)
                        with fake._lock:
                            fake.bytes_sent += len(piece)
                    if chunked:
                        self.wfile.write(b"0\r\n\r\n")
                    self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError):
                    fake.shaped_cut = True
                    self.close_connection = True
                finally:
                    fake.shaped_done.set()

            def _send_dripped(self, success: dict, seconds: float, headers_too: bool):
                body = json.dumps(success).encode()
                head = (f"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                        f"Content-Length: {len(body)}\r\n\r\n").encode()
                data = head + body
                start = 0 if headers_too else len(head)
                self.wfile.write(data[:start])

                def drops():
                    for i in range(start, len(data)):
                        time.sleep(seconds)
                        yield data[i:i + 1]
                self._stream(drops(), chunked=False)

            def do_GET(self):
                self._send(404, fake.error_body(404, f"no route GET {self.path}"))

            def do_POST(self):
                length = int(self.headers.get("Content-Length") or 0)
                body = self.rfile.read(length) if length else b""
                try:
                    parsed = json.loads(body) if body else None
                except ValueError:
                    parsed = None
                headers = {k.lower(): v for k, v in self.headers.items()}
                with fake._lock:
                    fake.requests.append(RecordedRequest("POST", self.path, headers, parsed, body))
                fault = fake._next_fault()
                shape = fault if fault is not None and fault[0] in ("huge", "drip") else None
                if fault is not None and shape is None:
                    if fault[0] == "fail":
                        _, status, payload, extra = fault
                        if payload is None:
                            payload = fake.error_body(status, _DEFAULT_MESSAGES.get(
                                status, f"scripted failure {status}"))
                        self._send(status, payload, extra)
                        return
                    if fault[0] == "delay":
                        time.sleep(fault[1])
                    elif fault[0] == "malformed":
                        self._send(200, "<html><body>502 Bad Gateway (upstream)</body>",
                                   content_type="application/json")
                        return
                if not fake.matches(self.path):
                    self._send(404, fake.error_body(404, f"no route POST {self.path}"))
                    return
                if not isinstance(parsed, dict):
                    self._send(400, fake.error_body(400, "request body is not a JSON object"))
                    return
                refusal = fake.check_auth(headers, parsed)
                if refusal is not None:
                    self._send(refusal[0], fake.error_body(*refusal))
                    return
                problem = fake.schema_problem(parsed)
                if problem is not None:
                    self._send(400, fake.error_body(400, problem))
                    return
                try:
                    text = fake.responder(parsed)
                except Exception as e:  # a broken responder is a server error
                    self._send(500, fake.error_body(500, f"responder failed: {e!r}"))
                    return
                if shape is not None and shape[0] == "huge":
                    self._send_huge(parsed, shape[1], shape[2])
                elif shape is not None:
                    self._send_dripped(fake.success_body(self.path, parsed, str(text)), *shape[1:])
                else:
                    self._send(200, fake.success_body(self.path, parsed, str(text)))

        return Handler


def _pieces(n_bytes: int, size: int = 1 << 16):
    piece = b"x" * size
    while n_bytes > 0:
        yield piece[:n_bytes]
        n_bytes -= size


_DEFAULT_MESSAGES = {
    400: "Invalid request.",
    401: "Incorrect API key provided.",
    403: "Permission denied.",
    404: "Not found.",
    408: "Request timeout.",
    409: "Conflict.",
    429: "Rate limit reached for requests. Please try again later.",
    500: "The server had an error while processing your request.",
    502: "Bad gateway.",
    503: "The engine is currently overloaded, please try again later.",
    529: "Overloaded.",
}


# --------------------------------------------------------------------------
# OpenAI Chat Completions (also vLLM, SGLang, Ollama, OpenRouter, Gemini-compat)
# --------------------------------------------------------------------------

class FakeOpenAIServer(FakeProviderServer):
    api_prefix = "/v1"
    provider_name = "openai"

    def matches(self, path: str) -> bool:
        return path.split("?")[0] == "/v1/chat/completions"

    def check_auth(self, headers, request):
        if self.api_key is None:
            return None
        if headers.get("authorization") != f"Bearer {self.api_key}":
            return 401, "Incorrect API key provided. You can find your API key at your provider."
        return None

    def error_body(self, status, message):
        kind = {400: "invalid_request_error", 401: "invalid_request_error",
                404: "invalid_request_error", 429: "rate_limit_exceeded"}.get(status, "server_error")
        return {"error": {"message": message, "type": kind, "param": None,
                          "code": "invalid_api_key" if status == 401 else None}}

    def schema_problem(self, request):
        return fake_structured.openai_problem(request, self.reject_schema, self.require_schema)

    def success_body(self, path, request, text):
        prompt = self.prompt_tokens(request)
        completion = _tokens(text)
        message = {"role": "assistant", "content": text}
        usage = {"prompt_tokens": prompt, "completion_tokens": completion}
        if self.thinking_text:
            message["reasoning_content"] = self.thinking_text
            thought = _tokens(self.thinking_text)
            usage["completion_tokens"] += thought
            usage["completion_tokens_details"] = {"reasoning_tokens": thought}
        usage["total_tokens"] = usage["prompt_tokens"] + usage["completion_tokens"]
        return {"id": f"chatcmpl-fake{next(self._ids)}", "object": "chat.completion",
                "created": int(time.time()), "model": request.get("model", ""),
                "choices": [{"index": 0, "message": message, "logprobs": None,
                             "finish_reason": "stop"}],
                "usage": usage}

    @staticmethod
    def request_text(request_json: dict) -> str:
        return _last_user_text(request_json)

    @staticmethod
    def request_images(request_json: dict) -> list[bytes]:
        out = []
        for m in request_json.get("messages", []):
            content = m.get("content")
            if not isinstance(content, list):
                continue
            for p in content:
                if p.get("type") != "image_url":
                    continue
                url = p["image_url"]["url"] if isinstance(p["image_url"], dict) else p["image_url"]
                out.append(base64.b64decode(url.split(",", 1)[1]))
        return out

    @staticmethod
    def request_views(request_json: dict) -> list[str]:
        return _views_of(p.get("text") for m in request_json.get("messages", [])
                         if isinstance(m.get("content"), list) for p in m["content"])

    def prompt_tokens(self, request):
        system = " ".join(m.get("content", "") for m in request.get("messages", [])
                          if m.get("role") == "system" and isinstance(m.get("content"), str))
        return (_tokens(system) + _tokens(self.request_text(request))
                + 85 * len(self.request_images(request)) + 7)


# --------------------------------------------------------------------------
# Gemini generateContent
# --------------------------------------------------------------------------

class FakeGeminiServer(FakeProviderServer):
    api_prefix = "/v1beta"
    provider_name = "gemini"

    def matches(self, path: str) -> bool:
        p = path.split("?")[0]
        return p.startswith("/v1beta/models/") and p.endswith(":generateContent")

    def check_auth(self, headers, request):
        if self.api_key is None:
            return None
        key = headers.get("x-goog-api-key")
        if key is None:
            return 403, "Method doesn't allow unregistered callers (callers without established identity). Please use API Key or other form of API consumer identity to call this API."
        if key != self.api_key:
            return 400, "API key not valid. Please pass a valid API key."
        return None

    def error_body(self, status, message):
        state = {400: "INVALID_ARGUMENT", 401: "UNAUTHENTICATED", 403: "PERMISSION_DENIED",
                 404: "NOT_FOUND", 429: "RESOURCE_EXHAUSTED", 500: "INTERNAL",
                 503: "UNAVAILABLE"}.get(status, "UNKNOWN")
        err = {"code": status, "message": message, "status": state}
        if status == 400 and message.startswith("API key not valid"):
            err["details"] = [{"@type": "type.googleapis.com/google.rpc.ErrorInfo",
                               "reason": "API_KEY_INVALID", "domain": "googleapis.com"}]
        return {"error": err}

    def schema_problem(self, request):
        return fake_structured.gemini_problem(request, self.reject_schema, self.require_schema)

    def success_body(self, path, request, text):
        model = path.split("/models/", 1)[1].split(":", 1)[0]
        parts = []
        usage = {"promptTokenCount": self.prompt_tokens(request),
                 "candidatesTokenCount": _tokens(text)}
        thinking = (request.get("generationConfig") or {}).get("thinkingConfig")
        if self.thinking_text and thinking:
            parts.append({"text": self.thinking_text, "thought": True})
            usage["thoughtsTokenCount"] = _tokens(self.thinking_text)
        parts.append({"text": text})
        usage["totalTokenCount"] = (usage["promptTokenCount"] + usage["candidatesTokenCount"]
                                    + usage.get("thoughtsTokenCount", 0))
        return {"candidates": [{"content": {"role": "model", "parts": parts},
                                "finishReason": "STOP", "index": 0}],
                "usageMetadata": usage, "modelVersion": model,
                "responseId": f"fake-{next(self._ids)}"}

    @staticmethod
    def request_text(request_json: dict) -> str:
        contents = request_json.get("contents") or []
        if not contents:
            return ""
        texts = [p["text"] for p in contents[-1].get("parts", []) if "text" in p]
        return texts[-1] if texts else ""

    @staticmethod
    def request_images(request_json: dict) -> list[bytes]:
        out = []
        for c in request_json.get("contents") or []:
            for p in c.get("parts", []):
                blob = p.get("inline_data") or p.get("inlineData")
                if blob:
                    out.append(base64.b64decode(blob["data"]))
        return out

    @staticmethod
    def request_views(request_json: dict) -> list[str]:
        return _views_of(p.get("text") for c in request_json.get("contents") or []
                         for p in c.get("parts", []))

    def prompt_tokens(self, request):
        system = " ".join(p.get("text", "") for p in
                          (request.get("systemInstruction") or {}).get("parts", []))
        return (_tokens(system) + _tokens(self.request_text(request))
                + 258 * len(self.request_images(request)))


# --------------------------------------------------------------------------
# Anthropic Messages
# --------------------------------------------------------------------------

class FakeAnthropicServer(FakeProviderServer):
    api_prefix = "/v1"
    provider_name = "anthropic"

    def matches(self, path: str) -> bool:
        return path.split("?")[0] == "/v1/messages"

    def check_auth(self, headers, request):
        if "anthropic-version" not in headers:
            return 400, "anthropic-version: header is required"
        if self.api_key is not None and headers.get("x-api-key") != self.api_key:
            return 401, "invalid x-api-key"
        thinking = request.get("thinking")
        if thinking and thinking.get("type") == "enabled":
            budget = int(thinking.get("budget_tokens", 0))
            if budget < 1024:
                return 400, "thinking.enabled.budget_tokens: Input should be greater than or equal to 1024"
            if int(request.get("max_tokens", 0)) <= budget:
                return 400, "`max_tokens` must be greater than `thinking.budget_tokens`."
            if "temperature" in request and request["temperature"] != 1:
                return 400, "`temperature` may only be set to 1 when thinking is enabled."
        return None

    def error_body(self, status, message):
        kind = {400: "invalid_request_error", 401: "authentication_error",
                403: "permission_error", 404: "not_found_error", 429: "rate_limit_error",
                529: "overloaded_error"}.get(status, "api_error")
        return {"type": "error", "error": {"type": kind, "message": message}}

    def schema_problem(self, request):
        return fake_structured.anthropic_problem(request, self.reject_schema, self.require_schema)

    def success_body(self, path, request, text):
        content = []
        output = _tokens(text)
        if self.thinking_text and request.get("thinking"):
            content.append({"type": "thinking", "thinking": self.thinking_text,
                            "signature": "fake-signature"})
            output += _tokens(self.thinking_text)
        n = next(self._ids)
        tool_use = fake_structured.anthropic_tool_use(request, text, f"toolu_fake{n}")
        content.append(tool_use or {"type": "text", "text": text})
        return {"id": f"msg_fake{n}", "type": "message", "role": "assistant",
                "model": request.get("model", ""), "content": content,
                "stop_reason": "tool_use" if tool_use else "end_turn", "stop_sequence": None,
                "usage": {"input_tokens": self.prompt_tokens(request), "output_tokens": output,
                          "cache_creation_input_tokens": 0, "cache_read_input_tokens": 0}}

    @staticmethod
    def request_text(request_json: dict) -> str:
        return _last_user_text(request_json)

    @staticmethod
    def request_images(request_json: dict) -> list[bytes]:
        out = []
        for m in request_json.get("messages", []):
            content = m.get("content")
            if not isinstance(content, list):
                continue
            for b in content:
                if b.get("type") == "image" and (b.get("source") or {}).get("type") == "base64":
                    out.append(base64.b64decode(b["source"]["data"]))
        return out

    @staticmethod
    def request_views(request_json: dict) -> list[str]:
        return _views_of(b.get("text") for m in request_json.get("messages", [])
                         if isinstance(m.get("content"), list) for b in m["content"])

    def prompt_tokens(self, request):
        system = request.get("system") if isinstance(request.get("system"), str) else ""
        return (_tokens(system or "") + _tokens(self.request_text(request))
                + 340 * len(self.request_images(request)))


__all__ = ["FakeAnthropicServer", "FakeGeminiServer", "FakeOpenAIServer", "FakeProviderServer",
           "RecordedRequest", "Responder"]

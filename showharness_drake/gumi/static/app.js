// GUMI page: one WebSocket carries the state (JSON) and the views (binary:
// one byte view index, then the JPEG). Keys and buttons send commands.
"use strict";
const KEYS = { w: "w", s: "s", a: "a", d: "d", q: "q", e: "e", z: "z", x: "x", g: "g", r: "r", f: "f" };
const $ = (id) => document.getElementById(id);
let ws = null, views = [], arms = [], state = null, sizeChoice = "fine";
let notice = "";      // the server's last answer to this page's own message
let wantedArm = null; // an arm picked here that the server's state does not show yet
const urls = {};

function connect() {
  const token = new URLSearchParams(location.search).get("token");
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${scheme}://${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : ""));
  ws.binaryType = "arraybuffer";
  ws.onmessage = (event) => {
    if (typeof event.data === "string") return onMessage(JSON.parse(event.data));
    const bytes = new Uint8Array(event.data);
    const view = views[bytes[0]];
    const img = $(`view-${view}`);
    if (!img) return;
    const url = URL.createObjectURL(new Blob([bytes.subarray(1)], { type: "image/jpeg" }));
    img.onload = () => { if (urls[view]) URL.revokeObjectURL(urls[view]); urls[view] = url; };
    img.src = url;
    img.dataset.frames = String(Number(img.dataset.frames || 0) + 1);
  };
  ws.onclose = () => { $("instruction").textContent = "disconnected; reload the page"; document.body.dataset.connected = "no"; };
}

function send(message) {
  notice = "";
  if (ws && ws.readyState === 1) ws.send(JSON.stringify(message));
}
function step(command) { send({ type: "step", command }); }

function onMessage(m) {
  if (m.type === "hello") {
    views = m.views;
    $("views").innerHTML = views.map((v) =>
      `<figure><img id="view-${v}" alt="${v}" data-frames="0"><figcaption>${v}</figcaption></figure>`).join("");
    document.body.dataset.client = m.client;
    arms = m.arms || [];
    // The arm selector and the per-arm status: only on a rig of several arms.
    $("arm-panel").classList.toggle("hidden", arms.length < 2);
    $("arm-select").innerHTML = arms.map((a, i) =>
      `<label><input type="radio" name="arm" value="${a}"> ${a} <kbd>${i + 1}</kbd></label>`).join("");
    for (const r of document.querySelectorAll('input[name="arm"]'))
      r.addEventListener("change", () => { selectArm(r.value); r.blur(); });  // the keys drive again
  } else if (m.type === "error") {
    notice = m.message;
    wantedArm = null;
    $("error").textContent = notice;
  } else if (m.type === "state") {
    state = m;
    render(m);
  }
}

function render(s) {
  document.body.dataset.connected = "yes";
  document.body.dataset.step = s.step;
  document.body.dataset.mode = s.mode || "";
  document.body.dataset.controller = s.controller ? "yes" : "no";
  document.body.dataset.executing = s.executing ? "yes" : "no";
  document.body.dataset.ended = s.outcome ? "yes" : "no";
  $("instruction").textContent = s.instruction;
  $("badge-step").textContent = `step ${s.step}/${s.cap}`;
  $("badge-station").textContent = s.station === "hardware" ? "real robot" : "";
  $("badge-station").className = "badge" + (s.station === "hardware" ? " hardware" : " hidden");
  $("badge-size").textContent = typeof s.step_size === "number" ? `${s.step_size} m` : s.step_size;
  $("badge-mode").textContent = s.policy ? `${s.mode === "human" ? "you drive" : s.mode === "paused" ? "paused" : s.policy + " drives"}` : "you drive";
  const role = $("badge-role");
  role.textContent = s.controller ? "in control" : `watching (${s.clients} pages)`;
  role.className = "badge " + (s.controller ? "control" : "watch");
  const last = arms.length > 1 ? s.arms[s.arm].last : s.last;   // the selected arm's
  $("last-arm").textContent = arms.length > 1 ? `(${s.arm})` : "";
  $("last").innerHTML = last ? `${last.token} <span class="${last.status}">${last.status}${last.reason ? ": " + escapeHtml(last.reason) : ""}</span>` : "–";
  $("width").textContent = width(s.gripper_width);
  document.body.dataset.arm = s.arm;
  if (wantedArm === s.arm) wantedArm = null;
  for (const r of document.querySelectorAll('input[name="arm"]')) r.checked = r.value === (wantedArm || s.arm);
  $("arm-status").innerHTML = arms.length < 2 ? "" : arms.map((a) => {
    const st = s.arms[a], l = st.last;
    return `<tr class="${a === s.arm ? "selected" : ""}"><td>${a}</td><td>${l ? l.token : "–"}</td>` +
      `<td>${l ? l.status : ""}</td><td>${width(st.gripper_width)}</td><td>${st.done ? "DONE" : ""}</td></tr>`;
  }).join("");
  const o = s.outcome;
  // On hardware nothing checks the task: success stays unknown until the person marks it.
  const verdict = o && (o.success == null ? "ended, success unknown" : o.success ? "success" : "not successful");
  $("outcome").textContent = o ? `${verdict} (${o.reason})` +
    (s.mark && s.mark.success != null ? ` · marked ${s.mark.success ? "success" : "failure"}` : "") :
    (s.executing ? "executing…" : "waiting for you");
  $("error").textContent = s.error || notice;
  $("folder").textContent = s.episode || "";
  $("seed").placeholder = s.seed;
  $("policy-panel").classList.toggle("hidden", !s.policy);
  $("policy-name").textContent = s.policy || "";
  for (const b of document.querySelectorAll("button, #chunk")) b.disabled = !s.controller;
  $("history").innerHTML = s.history.slice().reverse().map((r) =>
    `<tr><td>${r.step + 1}</td><td>${r.arm}</td><td>${r.token}</td><td>${r.step_size}</td>` +
    `<td class="${r.source === "human" ? "human" : ""}">${r.source}</td>` +
    `<td>${r.status}${r.reason ? ": " + escapeHtml(r.reason) : ""}</td><td>${escapeHtml(r.reasoning || "")}</td></tr>`).join("");
}

function width(w) { return w == null ? "–" : `${(w * 100).toFixed(1)} cm`; }

function selectArm(arm) {
  if (!arm) return;
  wantedArm = arm;
  send({ type: "arm", arm });
}

function escapeHtml(text) {
  return String(text).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
}

function setSize(choice) {
  sizeChoice = choice;
  for (const r of document.querySelectorAll('input[name="size"]')) r.checked = r.value === choice;
  send({ type: "step_size", value: choice === "custom" ? Number($("custom-size").value) : choice });
}

document.addEventListener("keydown", (event) => {
  if (event.target.tagName === "INPUT" || event.ctrlKey || event.metaKey || event.altKey) return;
  const key = event.key.toLowerCase();
  if (KEYS[key]) step(KEYS[key]);
  else if (key === "enter") step("done");
  else if (key === "tab" && arms.length > 1 && state) selectArm(arms[(arms.indexOf(state.arm) + 1) % arms.length]);
  else if (/^[1-9]$/.test(key) && arms.length > 1) selectArm(arms[Number(key) - 1]);
  else if (key === "c") setSize(sizeChoice === "coarse" ? "fine" : "coarse");
  else if (key === " " && state && state.policy) send({ type: "mode", mode: state.mode === "paused" ? "policy" : "paused" });
  else if (key === "h" && state && state.policy) send({ type: "mode", mode: "policy" });
  else return;
  event.preventDefault();
});
$("chunk-form").addEventListener("submit", (event) => {
  event.preventDefault();
  const text = $("chunk").value.trim();
  if (text) step(text);
  $("chunk").value = "";
});
for (const r of document.querySelectorAll('input[name="size"]')) r.addEventListener("change", () => setSize(r.value));
$("custom-size").addEventListener("change", () => setSize("custom"));
$("pause").onclick = () => send({ type: "mode", mode: "paused" });
$("resume").onclick = () => send({ type: "mode", mode: "policy" });
$("takeover").onclick = () => send({ type: "mode", mode: "human" });
$("handback").onclick = () => send({ type: "mode", mode: "policy" });
$("mark-success").onclick = () => send({ type: "mark", success: true });
$("mark-failure").onclick = () => send({ type: "mark", success: false });
$("save").onclick = () => send({ type: "mark", success: null });
$("discard").onclick = () => send({ type: "discard" });
$("new").onclick = () => {
  const seed = $("seed").value === "" ? null : Number($("seed").value);
  send({ type: "new", seed });
};
connect();

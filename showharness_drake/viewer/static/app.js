// The viewer's page: read-only. Every value from the episode is shown as
// text (textContent), never as markup: an episode folder is input.
"use strict";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
let episode = null;
let positions = [];         // the steps, then the episode's end

function el(tag, text, cls) {
  const node = document.createElement(tag);
  if (text !== undefined && text !== null) node.textContent = String(text);
  if (cls) node.className = cls;
  return node;
}

function mm(vector) {
  if (!Array.isArray(vector)) return "–";
  return vector.map((v) => (v === null ? "?" : (1000 * v).toFixed(1))).join(", ");
}

function width(value) {
  return value === null || value === undefined ? "?" : value.toFixed(3);
}

function query(extra) {
  const q = new URLSearchParams(extra);
  q.set("path", episode.path);
  return q.toString();
}

async function getJson(url) {
  const response = await fetch(url);
  const body = await response.json();
  if (!response.ok) throw new Error(body.detail || response.statusText);
  return body;
}

function showError(error) {
  $("error").textContent = String(error.message || error);
}

function showList(data) {
  $("list").classList.remove("hidden");
  $("instruction").textContent = `${data.episodes.length} episode(s)`;
  $("list-root").textContent = data.root;
  const body = $("list-rows");
  for (const entry of data.episodes) {
    const tr = document.createElement("tr");
    const link = el("a", entry.path || ".");
    link.href = "/?" + new URLSearchParams({ episode: entry.path });
    const first = document.createElement("td");
    first.appendChild(link);
    tr.appendChild(first);
    if (entry.error) {
      const td = el("td", entry.error, "blocked");
      td.colSpan = 6;
      tr.appendChild(td);
    } else {
      const result = entry.success === true ? "success" : entry.success === false ? "failure" : "–";
      for (const value of [entry.task, entry.policy, entry.seed, entry.status,
        `${result}${entry.reason ? " (" + entry.reason + ")" : ""}`, entry.steps]) {
        tr.appendChild(el("td", value ?? "–"));
      }
    }
    body.appendChild(tr);
  }
  document.body.dataset.loaded = "list";
}

async function showEpisode(path, fromList) {
  episode = await getJson("/api/episode?" + new URLSearchParams({ path }));
  $("episode").classList.remove("hidden");
  if (fromList) $("back").classList.remove("hidden");
  $("instruction").textContent = episode.instruction || episode.task;
  $("badge-status").textContent = episode.status + (episode.truncated_tail ? " (last row cut)" : "");
  $("badge-status").className = "badge" + (episode.status === "finished" ? "" : " bad");
  const result = episode.success === true ? "success" : episode.success === false ? "failure" : "";
  $("badge-result").textContent = result && `${result} (${episode.reason})`;
  $("badge-result").className = "badge " + (episode.success ? "good" : "bad");
  $("folder").textContent = `${episode.policy} · seed ${episode.seed} · ${episode.condition}` +
    (episode.detail ? ` · ${episode.detail}` : "");
  const views = $("views");
  for (const view of episode.views) {
    const figure = el("figure");
    figure.id = `view-${view}`;
    const img = el("img");
    img.alt = view;
    const missing = el("div", "no frame", "missing hidden");
    figure.append(img, missing, el("figcaption", view));
    views.appendChild(figure);
  }
  positions = episode.steps.slice();
  if (episode.final.length || episode.status !== "running") positions.push({ end: true });
  const slider = $("slider");
  slider.max = Math.max(positions.length - 1, 0);
  slider.addEventListener("input", () => go(Number(slider.value)));
  $("prev").addEventListener("click", () => go(current() - 1));
  $("next").addEventListener("click", () => go(current() + 1));
  document.addEventListener("keydown", (event) => {
    const moves = { ArrowLeft: current() - 1, ArrowRight: current() + 1, Home: 0,
                    End: positions.length - 1 };
    if (event.key in moves) {
      event.preventDefault();
      go(moves[event.key]);
    }
  });
  const wanted = Number(params.get("step"));
  const start = positions.findIndex((p) => !p.end && p.step === wanted);
  go(start >= 0 ? start : 0);
  document.body.dataset.loaded = "episode";
}

function current() {
  return Number(document.body.dataset.position || 0);
}

function go(index) {
  if (!positions.length) {
    $("position").textContent = "no steps recorded";
    return;
  }
  index = Math.min(Math.max(index, 0), positions.length - 1);
  const at = positions[index];
  document.body.dataset.position = index;
  $("slider").value = index;
  const steps = episode.steps.length;
  $("position").textContent = at.end ? "end of the episode" : `step ${at.step + 1} of ${steps}`;
  $("badge-step").textContent = at.end ? `end · ${steps} steps` : `step ${at.step + 1}/${steps}`;
  document.body.dataset.step = at.end ? "end" : at.step;
  for (const view of episode.views) {
    const figure = $(`view-${view}`);
    const img = figure.querySelector("img");
    const missing = figure.querySelector(".missing");
    let url = null;
    if (at.end && episode.final.includes(view)) url = "/api/frame?" + query({ view, final: 1 });
    else if (!at.end && at.row !== null) url = "/api/frame?" + query({ view, row: at.row });
    img.classList.toggle("hidden", url === null);
    missing.classList.toggle("hidden", url !== null);
    missing.textContent = at.end ? "no final frame (the run stopped before its end)"
                                 : "no frame: this unit never settled (the run stopped)";
    if (url !== null && img.getAttribute("src") !== url) img.src = url;
  }
  showRows(at);
  showCalls(at.calls || []);
  showEvents(at.events || []);
}

function showRows(at) {
  const body = $("rows");
  body.replaceChildren();
  const reasons = $("reasons");
  reasons.replaceChildren();
  const thinking = [];
  if (at.end) {
    const tr = document.createElement("tr");
    const td = el("td", `${episode.status}: ${episode.reason || "–"} ${episode.detail || ""}`);
    td.colSpan = 7;
    tr.appendChild(td);
    body.appendChild(tr);
  }
  for (const row of at.rows || []) {
    const tr = document.createElement("tr");
    const status = row.status + (row.timed_out ? " (timed out)" : "");
    const rotation = (deg) => (Math.abs(deg) >= 0.05 ? ` ⟳${deg.toFixed(1)}°` : "");
    tr.append(el("td", row.arm), el("td", `${row.token} ${row.step_size ?? ""}`),
              el("td", status, row.timed_out ? "timed_out" : row.status),
              el("td", mm(row.applied) + rotation(row.applied_rotation_deg)),
              el("td", mm(row.measured) + rotation(row.measured_rotation_deg)),
              el("td", width(row.gripper_width) + " → " + width(row.gripper_width_after)),
              el("td", row.source));
    body.appendChild(tr);
    if (row.reason) reasons.appendChild(el("div", `${row.arm ? row.arm + ": " : ""}${row.reason}`));
    if (row.reasoning) thinking.push((at.rows.length > 1 && row.arm ? row.arm + ": " : "") + row.reasoning);
  }
  if (!at.end && !(at.rows || []).length) {
    reasons.appendChild(el("div", "no row: the run stopped before this unit settled"));
  }
  $("reasoning").textContent = thinking.join("\n") || "–";
}

function showCalls(calls) {
  const box = $("calls");
  box.replaceChildren();
  $("call-count").textContent = calls.length ? `(${calls.length})` : "";
  if (!calls.length) box.appendChild(el("div", "none at this step", "meta"));
  for (const call of calls) {
    const item = el("div", null, "call");
    const facts = [call.role, call.arm, call.model, call.outcome,
      call.valid === false ? "invalid answer" : null,
      call.latency_s != null ? `${call.latency_s.toFixed(2)} s` : null,
      call.cached ? "cached" : null, call.images.length ? "images: " + call.images.join(", ") : null];
    item.appendChild(el("div", facts.filter(Boolean).join(" · "), "meta"));
    const prompt = el("details");
    prompt.appendChild(el("summary", "prompt"));
    if (call.system) prompt.appendChild(el("pre", call.system));
    prompt.appendChild(el("pre", call.prompt, "prompt"));
    item.appendChild(prompt);
    item.appendChild(el("div", "answer", "meta"));
    item.appendChild(el("pre", call.answer, "answer"));
    box.appendChild(item);
  }
}

function showEvents(events) {
  $("events-panel").classList.toggle("hidden", !events.length);
  const box = $("events");
  box.replaceChildren();
  for (const event of events) {
    const { step, event: kind, ...rest } = event;
    box.appendChild(el("div", `${kind}: ${JSON.stringify(rest)}`, "meta"));
  }
}

async function start() {
  try {
    if (params.has("episode")) {
      await showEpisode(params.get("episode"), true);
      return;
    }
    const data = await getJson("/api/episodes");
    if (data.episodes.length === 1 && data.episodes[0].path === "") await showEpisode("", false);
    else showList(data);
  } catch (error) {
    showError(error);
    document.body.dataset.loaded = "error";
  }
}

start();

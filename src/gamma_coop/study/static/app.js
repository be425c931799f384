// The participant's page: one session (its token is the last part of the URL), one page of the protocol at a
// time, as the server describes it; games are played over a websocket, the server owning the game.
"use strict";

const token = location.pathname.split("/").pop();
const api = `/api/s/${token}`;
const main = document.getElementById("main");
const KEY_ACTIONS = { ArrowUp: 0, ArrowDown: 1, ArrowRight: 2, ArrowLeft: 3, " ": 5, Spacebar: 5 };
let page = null;

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v;
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else node.setAttribute(k, v);
  }
  for (const child of children) node.append(child);
  return node;
}

async function load() {
  const response = await fetch(api);
  if (!response.ok) {
    main.replaceChildren(el("p", { class: "error" }, "This session does not exist."));
    return;
  }
  page = await response.json();
  render();
}

function render() {
  document.title = page.study;
  document.getElementById("study-title").textContent = page.study;
  document.getElementById("progress").textContent = `page ${page.index + 1} of ${page.steps}`;
  const header = el("h2", {}, page.title || "");
  if (page.kind === "practice" || page.kind === "game") return renderGame(header);
  const body = [header];
  if (page.text) for (const para of page.text.split(/\n\s*\n/)) body.push(el("p", {}, para));
  if (page.kind === "done") {
    body.push(el("p", { class: "code", id: "completion-code" }, page.completion_code));
    main.replaceChildren(...body);
    return;
  }
  const form = el("form", { id: "page-form", onsubmit: submitForm });
  for (const q of page.questions) form.append(renderQuestion(q));
  form.append(el("p", { class: "error", id: "form-error" }));
  form.append(el("button", { type: "submit", id: "continue" }, "Continue"));
  body.push(form);
  main.replaceChildren(...body);
}

function renderQuestion(q) {
  const box = el("fieldset", { class: `question ${q.kind}`, "data-key": q.key });
  box.append(el("legend", {}, q.text));
  if (q.kind === "likert") {
    const scale = el("div", { class: "scale" });
    q.options.forEach((label, i) => {
      const id = `${q.key}-${i + 1}`;
      scale.append(el("label", { for: id },
        el("input", { type: "radio", name: q.key, value: String(i + 1), id }), el("span", {}, label)));
    });
    box.append(scale);
  } else if (q.kind === "consent") {
    box.append(el("label", {}, el("input", { type: "checkbox", name: q.key, id: q.key }), " I agree"));
  } else {
    box.append(el("textarea", { name: q.key, rows: "3", maxlength: "2000" }));
  }
  return box;
}

function collectAnswers(form) {
  const answers = {};
  for (const q of page.questions) {
    if (q.kind === "likert") {
      const checked = form.querySelector(`input[name="${q.key}"]:checked`);
      answers[q.key] = checked ? Number(checked.value) : null;
    } else if (q.kind === "consent") {
      answers[q.key] = form.querySelector(`input[name="${q.key}"]`).checked || null;
    } else {
      answers[q.key] = form.querySelector(`textarea[name="${q.key}"]`).value;
    }
  }
  return answers;
}

async function submitForm(event) {
  event.preventDefault();
  const form = event.target;
  const response = await fetch(`${api}/submit`, {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-CSRF-Token": page.csrf },
    body: JSON.stringify({ step: page.index, answers: collectAnswers(form) }),
  });
  const data = await response.json();
  if (!response.ok) {
    form.querySelector("#form-error").textContent = typeof data.detail === "string" ? data.detail : "Please check your answers.";
    return;
  }
  page = data;
  render();
}

// ------------------------------------------------------------------------------------------------ the game
function renderGame(header) {
  const partner = page.partner === "human" ? "another participant" : "an AI partner";
  const status = el("p", { class: "status", id: "status" }, "Connecting…");
  const score = el("span", { id: "score" }, "0");
  const time = el("span", { id: "time-left" }, "–");
  const canvas = el("canvas", { id: "game", width: "10", height: "10" });
  main.replaceChildren(
    header,
    el("p", {}, `You play with ${partner}. Cook onion soups (3 onions in a pot), put them in a dish and serve them ` +
      "at the serving counter, together, as many as you can."),
    el("div", { class: "hud" }, el("span", {}, "Score: ", score), el("span", {}, "Time left: ", time, " s")),
    canvas, status,
    el("p", { class: "keys" }, el("kbd", {}, "←"), el("kbd", {}, "↑"), el("kbd", {}, "↓"), el("kbd", {}, "→"),
      " move / turn   ", el("kbd", {}, "Space"), " pick up, put down, use"),
  );
  playGame(canvas, status, score, time);
}

// A dropped connection (a network blip, a server restart) is retried with back-off while the participant is told
// what is happening; the server puts the reconnected page back into its game (or, when the round was lost, starts
// it again, which the page says). Codes 4403 / 4429: the server refused this session or socket; no retry. Code
// 4430: too many messages; the server takes this session back after a cool-down shorter than its abandon limit,
// which the back-off below reaches in time.
const RETRY_DELAYS_MS = [250, 500, 1000, 2000, 4000];
const GIVE_UP_AFTER_MS = 120000;

function playGame(canvas, status, scoreEl, timeEl) {
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/${token}`;
  let ws = null;
  let game = null;
  let held = null;
  let repeat = null;
  let ended = false;
  let lostAt = null;
  let retries = 0;
  let noticeUntil = 0;               // a reconnection notice stays this long before the game clears it
  const send = (action) => { if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "action", action })); };
  const onKeyDown = (e) => {
    if (!(e.key in KEY_ACTIONS)) return;
    e.preventDefault();
    if (e.repeat) return;           // a held key is re-sent once per tick below, not at the keyboard's rate
    held = KEY_ACTIONS[e.key];
    send(held);
  };
  const onKeyUp = (e) => { if (KEY_ACTIONS[e.key] === held) held = null; };
  window.addEventListener("keydown", onKeyDown);
  window.addEventListener("keyup", onKeyUp);
  const cleanup = () => {
    window.removeEventListener("keydown", onKeyDown);
    window.removeEventListener("keyup", onKeyUp);
    clearInterval(repeat);
  };
  const onMessage = (event) => {
    const msg = JSON.parse(event.data);
    if (msg.type === "start") {
      retries = 0;
      game = { layout: msg.layout, seat: msg.seat, tick: msg.tick_ms };
      clearInterval(repeat);
      repeat = setInterval(() => { if (held !== null) send(held); }, msg.tick_ms);
      draw(canvas, game, msg.state);
      showState(msg.state);
      if (lostAt !== null) {
        status.textContent = msg.state.t === 0 ? "Reconnected. The round was lost and starts again from the beginning."
          : "Reconnected: the round goes on.";
        lostAt = null;
        noticeUntil = performance.now() + 4000;
      } else countdown(status, msg.countdown_s);
    } else if (msg.type === "state" && game) {
      if (performance.now() > noticeUntil) status.textContent = "";
      draw(canvas, game, msg);
      showState(msg);
    } else if (msg.type === "wait") {
      status.textContent = "Waiting for another participant to join…";
    } else if (msg.type === "error") {
      status.textContent = msg.error;
    } else if (msg.type === "saving") {
      status.textContent = "Saving your game… it goes on in a moment.";
    } else if (msg.type === "saved") {
      status.textContent = "";
    } else if (msg.type === "end") {
      ended = true;
      cleanup();
      ws.close();
      status.textContent = msg.status === "complete" ? `Round over: you scored ${msg.score} points together.`
        : msg.status === "refused" ? status.textContent
        : msg.reason === "absent" ? "A player was away for too much of the round, so it does not count; it will start again."
        : "The round was interrupted; it will start again.";
      setTimeout(load, msg.status === "complete" ? 1500 : 3000);
    }
  };
  const onClose = (event) => {
    if (ended) return;
    if (event.code === 4403 || event.code === 4429) {
      cleanup();
      status.textContent = event.reason || "The server refused this connection. Please reload the page.";
      return;
    }
    const now = performance.now();
    if (lostAt === null) lostAt = now;
    if (now - lostAt > GIVE_UP_AFTER_MS) {
      cleanup();
      status.textContent = "The connection could not be restored. Please reload the page to continue.";
      return;
    }
    const delay = RETRY_DELAYS_MS[Math.min(retries++, RETRY_DELAYS_MS.length - 1)];
    status.textContent = (event.code === 4430 ? "Too many key presses: " : "Connection lost: ") +
      `reconnecting in ${(delay / 1000).toFixed(1)} s… (while you are away your chef stands still)`;
    setTimeout(connect, delay);
  };
  function connect() {
    ws = new WebSocket(url);
    ws.onmessage = onMessage;
    ws.onclose = onClose;
  }
  connect();
  function showState(s) {
    scoreEl.textContent = String(s.score);
    timeEl.textContent = s.left_s.toFixed(0);
  }
}

function countdown(status, seconds) {
  const end = performance.now() + seconds * 1000;
  const tickDown = () => {
    const left = Math.ceil((end - performance.now()) / 1000);
    if (left > 0) { status.textContent = `Starting in ${left}…`; setTimeout(tickDown, 100); }
    else status.textContent = "Go!";
  };
  tickDown();
}

// ------------------------------------------------------------------------------------------------ drawing
const ONION = 1, TOMATO = 2, DISH = 3, SOUP = 4;
const CHEF_COLORS = ["#2f6fd6", "#e07b22"];
const DIRS = [[0, -1], [0, 1], [1, 0], [-1, 0]];

function draw(canvas, game, state) {
  const { grid, width, height } = game.layout;
  const tile = Math.max(32, Math.min(80, Math.floor(Math.min(760 / width, 520 / height))));
  if (canvas.width !== width * tile) { canvas.width = width * tile; canvas.height = height * tile; }
  const ctx = canvas.getContext("2d");
  for (let y = 0; y < height; y++) for (let x = 0; x < width; x++) drawTerrain(ctx, grid[y][x], x * tile, y * tile, tile);
  for (const [x, y, kind, onions, tomatoes, tick, cookTime, inPot] of state.objects) {
    if (inPot) drawPotContents(ctx, x * tile, y * tile, tile, onions, tomatoes, tick, cookTime, game.tick);
    else drawItem(ctx, kind, (x + 0.5) * tile, (y + 0.5) * tile, tile * 0.32, onions, tomatoes);
  }
  state.players.forEach((p, i) => drawChef(ctx, p, tile, CHEF_COLORS[i], i === game.seat));
}

function roundRect(ctx, x, y, w, h, r, fill, stroke) {
  ctx.beginPath();
  ctx.roundRect(x, y, w, h, r);
  if (fill) { ctx.fillStyle = fill; ctx.fill(); }
  if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = 2; ctx.stroke(); }
}

function drawTerrain(ctx, ch, px, py, t) {
  ctx.fillStyle = "#efe6d2";
  ctx.fillRect(px, py, t, t);
  ctx.strokeStyle = "#e0d5bd";
  ctx.lineWidth = 1;
  ctx.strokeRect(px + 0.5, py + 0.5, t - 1, t - 1);
  if (ch === " ") return;
  roundRect(ctx, px + 1, py + 1, t - 2, t - 2, t * 0.08, ch === "S" ? "#7fb37a" : "#a87a4d", "#7a5532");
  const cx = px + t / 2, cy = py + t / 2;
  if (ch === "P") {
    ctx.beginPath(); ctx.arc(cx, cy, t * 0.36, 0, 2 * Math.PI); ctx.fillStyle = "#3b3b3b"; ctx.fill();
    ctx.fillStyle = "#555"; ctx.fillRect(cx - t * 0.46, cy - t * 0.05, t * 0.1, t * 0.1); ctx.fillRect(cx + t * 0.36, cy - t * 0.05, t * 0.1, t * 0.1);
    ctx.beginPath(); ctx.arc(cx, cy, t * 0.28, 0, 2 * Math.PI); ctx.fillStyle = "#222"; ctx.fill();
  } else if (ch === "O" || ch === "T") {
    roundRect(ctx, px + t * 0.12, py + t * 0.12, t * 0.76, t * 0.76, t * 0.06, "#6b4a2b", "#4a321c");
    const kind = ch === "O" ? ONION : TOMATO;
    for (const [dx, dy] of [[-0.17, -0.12], [0.17, -0.12], [0, 0.15]]) drawItem(ctx, kind, cx + dx * t, cy + dy * t, t * 0.14);
  } else if (ch === "D") {
    for (let k = 0; k < 3; k++) drawItem(ctx, DISH, cx, cy + t * (0.12 - 0.1 * k), t * 0.3);
  } else if (ch === "S") {
    ctx.fillStyle = "#fff"; ctx.font = `bold ${Math.round(t * 0.2)}px sans-serif`; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    ctx.fillText("SERVE", cx, cy);
  }
}

function drawItem(ctx, kind, cx, cy, r, onions = 0, tomatoes = 0) {
  if (kind === ONION) {
    ctx.beginPath(); ctx.arc(cx, cy, r * 0.75, 0, 2 * Math.PI); ctx.fillStyle = "#e8c95a"; ctx.fill();
    ctx.strokeStyle = "#9c7a1e"; ctx.lineWidth = 1.5; ctx.stroke();
    ctx.beginPath(); ctx.moveTo(cx, cy - r * 0.75); ctx.lineTo(cx, cy - r * 1.05); ctx.strokeStyle = "#5c8a2e"; ctx.lineWidth = 2; ctx.stroke();
  } else if (kind === TOMATO) {
    ctx.beginPath(); ctx.arc(cx, cy, r * 0.75, 0, 2 * Math.PI); ctx.fillStyle = "#d8402f"; ctx.fill();
    ctx.strokeStyle = "#8e2216"; ctx.lineWidth = 1.5; ctx.stroke();
    ctx.beginPath(); ctx.arc(cx, cy - r * 0.7, r * 0.22, 0, 2 * Math.PI); ctx.fillStyle = "#4f8a2b"; ctx.fill();
  } else if (kind === DISH || kind === SOUP) {
    ctx.beginPath(); ctx.ellipse(cx, cy, r, r * 0.8, 0, 0, 2 * Math.PI); ctx.fillStyle = "#fafafa"; ctx.fill();
    ctx.strokeStyle = "#9a9a9a"; ctx.lineWidth = 1.5; ctx.stroke();
    if (kind === SOUP) {
      ctx.beginPath(); ctx.ellipse(cx, cy, r * 0.7, r * 0.55, 0, 0, 2 * Math.PI);
      ctx.fillStyle = tomatoes > onions ? "#c9452f" : "#e3a12f"; ctx.fill();
    }
  }
}

function drawPotContents(ctx, px, py, t, onions, tomatoes, tick, cookTime, tickMs) {
  const cx = px + t / 2, cy = py + t / 2;
  const items = [...Array(onions).fill(ONION), ...Array(tomatoes).fill(TOMATO)];
  if (tick >= 0) {  // cooking or ready: soup fills the pot, a bar shows the progress
    ctx.beginPath(); ctx.arc(cx, cy, t * 0.26, 0, 2 * Math.PI); ctx.fillStyle = tomatoes > onions ? "#c9452f" : "#e3a12f"; ctx.fill();
    const ready = tick >= cookTime;
    const frac = Math.min(1, tick / Math.max(1, cookTime));
    roundRect(ctx, px + t * 0.1, py + t * 0.8, t * 0.8, t * 0.12, 3, "#333");
    roundRect(ctx, px + t * 0.1, py + t * 0.8, t * 0.8 * frac, t * 0.12, 3, ready ? "#3cb043" : "#f0b429");
    ctx.fillStyle = "#fff"; ctx.font = `bold ${Math.round(t * 0.2)}px sans-serif`; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    // seconds left, not ticks: what a participant can plan with
    const secondsLeft = Math.ceil((cookTime - tick) * tickMs / 1000);
    ctx.fillText(ready ? "✓" : `${secondsLeft}s`, cx, cy);
  }
  items.forEach((kind, i) => drawItem(ctx, kind, cx + (i - (items.length - 1) / 2) * t * 0.2, py + t * 0.14, t * 0.09));
}

function drawChef(ctx, [x, y, dir, held, onions, tomatoes], t, color, isYou) {
  const cx = (x + 0.5) * t, cy = (y + 0.5) * t;
  const [dx, dy] = DIRS[dir];
  ctx.beginPath(); ctx.arc(cx, cy, t * 0.3, 0, 2 * Math.PI); ctx.fillStyle = color; ctx.fill();
  ctx.lineWidth = isYou ? 3 : 1.5; ctx.strokeStyle = isYou ? "#111" : "#444"; ctx.stroke();
  ctx.beginPath(); ctx.arc(cx - dx * t * 0.05, cy - dy * t * 0.05, t * 0.16, 0, 2 * Math.PI); ctx.fillStyle = "#fff"; ctx.fill();
  ctx.strokeStyle = "#bbb"; ctx.lineWidth = 1; ctx.stroke();  // the chef's hat
  for (const side of [-1, 1]) {  // eyes look where the chef faces
    const ex = cx + dx * t * 0.2 + -dy * side * t * 0.09, ey = cy + dy * t * 0.2 + dx * side * t * 0.09;
    ctx.beginPath(); ctx.arc(ex, ey, t * 0.035, 0, 2 * Math.PI); ctx.fillStyle = "#111"; ctx.fill();
  }
  if (held) drawItem(ctx, held, cx + dx * t * 0.33, cy + dy * t * 0.33, t * 0.16, onions, tomatoes);
  if (isYou) {
    ctx.fillStyle = "#111"; ctx.font = `bold ${Math.round(t * 0.18)}px sans-serif`; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
    ctx.fillText("YOU", cx, y * t + t * 0.2);
  }
}

load();

// The admin page: the token stays in this page's memory and travels only as a Bearer header.
"use strict";

let token = "";
const headers = () => ({ Authorization: `Bearer ${token}` });
const $ = (id) => document.getElementById(id);

function row(cells, tag = "td") {
  const tr = document.createElement("tr");
  for (const c of cells) { const td = document.createElement(tag); td.textContent = c; tr.append(td); }
  return tr;
}

async function refresh() {
  const response = await fetch("/api/admin/summary", { headers: headers() });
  if (!response.ok) { $("error").textContent = (await response.json()).detail; $("summary").hidden = true; return; }
  $("error").textContent = "";
  const s = await response.json();
  $("summary").hidden = false;
  $("status").textContent = s.status;
  $("counts").replaceChildren(row(["participants", "finished", ...Object.keys(s.games)], "th"),
    row([s.participants, s.finished, ...Object.values(s.games)]));
  $("agents").replaceChildren(row(["agent", "layout", "rounds", "mean score"], "th"),
    ...s.by_agent.map(([agent, layout, n, mean]) => row([agent ?? "(human)", layout, n, mean.toFixed(1)])));
}

$("login").addEventListener("submit", (e) => { e.preventDefault(); token = $("token").value; refresh(); });
$("invite").addEventListener("click", async () => {
  const response = await fetch("/api/admin/invite", { method: "POST", headers: headers() });
  $("invite-url").textContent = response.ok ? (await response.json()).url : "failed";
});
$("export").addEventListener("click", async () => {
  const response = await fetch("/api/admin/export", { headers: headers() });
  if (!response.ok) { $("error").textContent = (await response.json()).detail; return; }
  const link = document.createElement("a");
  link.href = URL.createObjectURL(await response.blob());
  link.download = "study_games.npz";
  link.click();
});

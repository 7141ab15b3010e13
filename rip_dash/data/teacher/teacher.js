// The teacher's view: table.json every 2 s, drawn with textContent only (a student's
// text is never parsed as HTML), the CSV link and "move everyone" for the chosen lab.
"use strict";
(function () {
  const params = new URLSearchParams(location.search);
  let lab = params.get("lab");
  let steps = 0;
  const $ = (id) => document.getElementById(id);

  function cell(row, text, cls) {
    const td = document.createElement(row.parentNode && row.parentNode.id === "head" ? "th" : "td");
    td.textContent = text;
    if (cls) td.className = cls;
    row.appendChild(td);
    return td;
  }

  function draw(data) {
    lab = data.lab;
    steps = data.steps;
    $("title").textContent = data.title;
    document.title = "rip-dash teacher: " + data.title;
    const select = $("lab");
    if (select.options.length !== data.labs.length || [...select.options].some((o, i) => o.value !== data.labs[i])) {
      select.replaceChildren();
      for (const id of data.labs) {
        const o = document.createElement("option");
        o.value = id;
        o.textContent = id;
        select.appendChild(o);
      }
    }
    select.value = data.lab;
    $("csv").href = "results.csv?lab=" + encodeURIComponent(data.lab);
    if (steps > 0) $("step").max = String(steps);
    const head = document.createElement("tr");
    $("head").replaceChildren(head);
    for (const text of ["name", "step", "score"]) cell(head, text);
    for (const q of data.questions) cell(head, q.id).title = "step " + (q.step + 1);
    const body = [];
    for (const r of data.rows) {
      const tr = document.createElement("tr");
      cell(tr, r.name || "(no name)");
      cell(tr, String(r.step + 1) + (steps ? " / " + steps : ""));
      cell(tr, r.score + " / " + data.questions.length);
      for (const q of data.questions) {
        const a = r.answers[q.id];
        if (!a) { cell(tr, "", "none"); continue; }
        const td = cell(tr, a.given + (a.length > a.given.length ? "\u2026" : ""), "answer " + (a.correct ? "right" : "wrong"));
        td.title = (a.correct ? "right" : "wrong") + ", " + a.tries + (a.tries === 1 ? " try: " : " tries: ") + a.given;
      }
      body.push(tr);
    }
    $("rows").replaceChildren(...body);
    const moved = data.move ? ", last move: step " + (data.move.step + 1) : "";
    status(data.rows.length + " students, updated " + new Date().toLocaleTimeString() + moved, false);
  }

  function status(text, error) {
    $("status").textContent = text;
    $("status").className = error ? "error" : "";
  }

  async function refresh() {
    try {
      const r = await fetch("table.json" + (lab ? "?lab=" + encodeURIComponent(lab) : ""), { cache: "no-store" });
      const data = await r.json();
      if (!r.ok) throw new Error(data.error || r.statusText);
      draw(data);
    } catch (e) {
      status("cannot read the class: " + e.message, true);
    }
  }

  $("lab").addEventListener("change", (ev) => { lab = ev.target.value; refresh(); });
  $("move").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const k = Number($("step").value);
    if (!Number.isInteger(k) || k < 1 || (steps && k > steps)) { status("choose a step from 1 to " + steps, true); return; }
    try {
      const r = await fetch("move", {
        method: "POST", headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ lab: lab, step: k - 1 }),
      });
      const data = await r.json();
      if (!r.ok) throw new Error(data.error || r.statusText);
      status("moved everyone to step " + k, false);
      refresh();
    } catch (e) {
      status("cannot move: " + e.message, true);
    }
  });
  refresh();
  setInterval(refresh, 2000);
})();

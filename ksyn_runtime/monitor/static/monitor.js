// ksyn monitor page: draws the state the server sends (live: server-sent events; a log: /api/state?t=S).
// Read-only: it only reads /api/state and /api/stream. Nothing here is fetched from another host.
"use strict";
(function () {
  const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"];
  const $ = (id) => document.getElementById(id);
  let treeSignature = "";
  let nodeElements = [];
  let lastEventSeq = 0;
  window.ksynUpdates = 0;

  function el(tag, cls, text) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    return e;
  }

  function buildTree(tree) {
    const root = $("tree");
    root.textContent = "";
    nodeElements = [];
    const lists = {};
    const top = el("ul");
    root.appendChild(top);
    tree.nodes.forEach((n, i) => {
      const li = el("li");
      const span = el("span", "node");
      span.dataset.node = n.name;
      span.dataset.status = n.status;
      span.appendChild(el("span", "name", n.name));
      span.appendChild(el("span", "kind", n.kind));
      span.appendChild(el("span", "fb", ""));
      li.appendChild(span);
      nodeElements.push(span);
      let parentList = top;
      if (n.parent >= 0 && n.parent < i) {
        if (!lists[n.parent]) {
          lists[n.parent] = el("ul");
          nodeElements[n.parent].parentNode.appendChild(lists[n.parent]);
        }
        parentList = lists[n.parent];
      }
      parentList.appendChild(li);
    });
  }

  function drawTree(tree) {
    if (!tree) return;
    const sig = tree.task + "|" + tree.nodes.map((n) => n.name + "/" + n.parent).join(",");
    if (sig !== treeSignature) {
      buildTree(tree);
      treeSignature = sig;
    }
    tree.nodes.forEach((n, i) => {
      const span = nodeElements[i];
      if (span.dataset.status !== n.status) span.dataset.status = n.status;
      const fb = span.lastChild;
      if (fb.textContent !== n.feedback) fb.textContent = n.feedback;
    });
    $("task").textContent = tree.task + "  (tick " + tree.tick + ", " + tree.t_s.toFixed(2) + " s)";
    const rs = $("run-status");
    rs.dataset.status = tree.status;
    rs.textContent = tree.status;
  }

  function drawRunning(running) {
    const box = $("running");
    box.textContent = "";
    if (!running) { box.appendChild(el("span", "muted", "nothing running")); return; }
    box.appendChild(el("span", "name", running.name));
    box.appendChild(el("span", "kind", " [" + running.kind + "] "));
    box.appendChild(el("span", "fb", running.feedback));
  }

  function drawBlackboard(board) {
    const body = $("blackboard").tBodies[0];
    body.textContent = "";
    Object.keys(board || {}).sort().forEach((k) => {
      const tr = el("tr");
      tr.appendChild(el("td", "", k));
      tr.appendChild(el("td", "", board[k]));
      body.appendChild(tr);
    });
  }

  function drawEvents(events, replace) {
    const list = $("events");
    if (replace) { list.textContent = ""; lastEventSeq = 0; }
    (events || []).forEach((e) => {
      if (e.seq <= lastEventSeq) return;
      lastEventSeq = e.seq;
      const li = el("li", e.level, "[" + e.t_s.toFixed(2) + " s] " + (e.node ? e.node + ": " : "") + e.message);
      list.appendChild(li);
    });
    while (list.children.length > 200) list.removeChild(list.firstChild);
    list.scrollTop = list.scrollHeight;
  }

  function drawPlot(rows, hand) {
    const c = $("plot");
    const g = c.getContext("2d");
    const W = c.width, H = c.height, pad = 34, mid = Math.round(H * 0.42);
    g.fillStyle = "#ffffff"; g.fillRect(0, 0, W, H);
    g.strokeStyle = "#d8dce4"; g.strokeRect(pad, 4, W - pad - 4, mid - 8); g.strokeRect(pad, mid + 4, W - pad - 4, H - mid - 20);
    g.fillStyle = "#445"; g.font = "11px sans-serif";
    g.fillText("grip N", 2, 14); g.fillText("joints rad", 2, mid + 14);
    if (!rows || rows.length === 0) { g.fillText("no hand state yet", pad + 8, mid / 2); return; }
    const t1 = rows[rows.length - 1][0], t0 = Math.min(rows[0][0], t1 - 1e-3);
    const x = (t) => pad + (W - pad - 6) * (t - t0) / Math.max(1e-3, t1 - t0);
    function series(col, top, bottom, lo, hi, color) {
      g.strokeStyle = color; g.lineWidth = 1.5; g.beginPath();
      let started = false;
      rows.forEach((r) => {
        const v = r[col];
        if (v === null || v === undefined) { started = false; return; }
        const y = bottom - (bottom - top) * (v - lo) / Math.max(1e-9, hi - lo);
        if (started) g.lineTo(x(r[0]), y); else { g.moveTo(x(r[0]), y); started = true; }
      });
      g.stroke();
    }
    let gmax = 0.5;
    rows.forEach((r) => { if (r[1] !== null && r[1] > gmax) gmax = r[1]; });
    series(1, 8, mid - 6, 0, gmax * 1.1, "#d62728");
    g.fillStyle = "#445"; g.fillText(gmax.toFixed(1), 2, 26);
    const nj = rows[0].length - 2;
    let jlo = 0, jhi = 0.5;
    rows.forEach((r) => { for (let j = 2; j < r.length; j++) { if (r[j] !== null) { jlo = Math.min(jlo, r[j]); jhi = Math.max(jhi, r[j]); } } });
    for (let j = 0; j < nj; j++) series(2 + j, mid + 8, H - 18, jlo, jhi * 1.05, COLORS[j % COLORS.length]);
    g.fillStyle = "#445";
    g.fillText((t1 - t0).toFixed(1) + " s", W - 40, H - 4);
    const legend = $("legend");
    const names = (hand && hand.joint_names) || [];
    const want = "grip|" + names.join("|");
    if (legend.dataset.names !== want) {
      legend.dataset.names = want;
      legend.textContent = "";
      const s = el("span", "", "grip force"); s.style.color = "#d62728"; legend.appendChild(s);
      names.forEach((n, j) => { const e = el("span", "", n); e.style.color = COLORS[j % COLORS.length]; legend.appendChild(e); });
    }
  }

  function apply(state, replaceEvents) {
    document.body.dataset.connected = "true";
    $("source").textContent = (state.mode === "log" ? "log " : "live ") + (state.source || "") + (state.cell ? "  cell " + state.cell : "");
    drawTree(state.tree);
    drawRunning(state.running);
    drawBlackboard(state.blackboard);
    drawPlot(state.plot, state.hand);
    drawEvents(state.events, replaceEvents);
    window.ksynUpdates += 1;
    document.body.dataset.updates = String(window.ksynUpdates);
  }

  function live() {
    const source = new EventSource("/api/stream");
    source.onmessage = (ev) => apply(JSON.parse(ev.data), false);
    source.onerror = () => { document.body.dataset.connected = "false"; };
  }

  function logView(first) {
    $("timebar").hidden = false;
    const slider = $("slider");
    slider.max = String(first.duration_s);
    let pending = false, again = false, timer = null;
    function load() {
      if (pending) { again = true; return; }
      pending = true;
      const t = Number(slider.value);
      $("t-label").textContent = t.toFixed(2);
      fetch("/api/state?t=" + t).then((r) => r.json()).then((s) => apply(s, true)).finally(() => {
        pending = false;
        if (again) { again = false; load(); }
      });
    }
    slider.addEventListener("input", load);
    $("play").addEventListener("click", () => {
      if (timer) { clearInterval(timer); timer = null; $("play").textContent = "play"; return; }
      $("play").textContent = "pause";
      let last = performance.now();
      timer = setInterval(() => {
        const now = performance.now();
        const t = Math.min(Number(slider.max), Number(slider.value) + (now - last) / 1000);
        last = now;
        slider.value = String(t);
        load();
        if (t >= Number(slider.max)) { clearInterval(timer); timer = null; $("play").textContent = "play"; }
      }, 100);
    });
    apply(first, true);
  }

  fetch("/api/state").then((r) => r.json()).then((s) => {
    if (s.mode === "log") logView(s); else { apply(s, true); live(); }
  });
})();

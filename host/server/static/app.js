// The pendulum dashboard: a websocket of telemetry into uPlot strip charts, and buttons that POST JSON.
"use strict";
(function () {
  const TICK_S = 0.01;
  const MAX_POINTS = 6000;                    // 60 s at 100 Hz
  const $ = (id) => document.getElementById(id);
  const state = { params: {}, table: [], states: {}, faults: {}, rows: [], dirty: false, frames: 0,
                  rateT0: performance.now(), rateN: 0 };
  window.__dash = { latencies: [], frames: 0, lastState: null, lastFault: null };   // read by tests and benchmarks

  // ---- charts --------------------------------------------------------------------------------------
  const cols = { t: [], theta: [], x: [], u: [], xdot: [], thetadot: [] };
  // the limits as dashed horizontal lines drawn by a hook (no data series to rebuild on every draw)
  function limitsPlugin(limits) {
    return { hooks: { draw: [(u) => {
      const ctx = u.ctx;
      ctx.save();
      ctx.setLineDash([6, 4]);
      ctx.lineWidth = 1;
      for (const [name, color] of limits) {
        const v = state.params[name];
        if (typeof v !== "number") continue;
        for (const sign of [1, -1]) {
          const y = u.valToPos(sign * v, "y", true);
          if (y < u.bbox.top || y > u.bbox.top + u.bbox.height) continue;
          ctx.strokeStyle = color;
          ctx.beginPath(); ctx.moveTo(u.bbox.left, y); ctx.lineTo(u.bbox.left + u.bbox.width, y); ctx.stroke();
        }
      }
      ctx.restore();
    }] } };
  }
  function makeChart(el, title, unit, series, limits) {
    const range = (u, lo, hi) => {          // the scale always shows the limits, and the signal if it goes beyond
      let m = 0;
      for (const [name] of limits) if (typeof state.params[name] === "number") m = Math.max(m, 1.15 * state.params[name]);
      return [Math.min(lo, -m), Math.max(hi, m)];
    };
    const opts = {
      title, width: el.clientWidth || 800, height: 170,
      scales: { x: { time: false }, y: limits.length ? { range } : {} },
      axes: [{ label: "t [s]" }, { label: unit }],
      series: [{ label: "t" }].concat(series),
      legend: { live: false },
      plugins: [limitsPlugin(limits)],
    };
    return new uPlot(opts, [[]].concat(series.map(() => [])), el);
  }
  const charts = {
    theta: makeChart($("chart-theta"), "θ (dashed: ±angle_limit red, ±capture_window amber)", "rad",
                     [{ label: "θ", stroke: "#0969da", width: 1.5 }],
                     [["angle_limit", "#cf222e"], ["capture_window", "#bf8700"]]),
    x: makeChart($("chart-x"), "x (dashed: ±cart_soft_limit)", "m", [{ label: "x", stroke: "#0969da", width: 1.5 }],
                 [["cart_soft_limit", "#cf222e"]]),
    u: makeChart($("chart-u"), "u (dashed: ±u_max)", "N (or m/s)", [{ label: "u", stroke: "#1a7f37", width: 1.2 }],
                 [["u_max", "#cf222e"]]),
    rates: makeChart($("chart-rates"), "ẋ, θ̇", "m/s, rad/s", [
      { label: "ẋ", stroke: "#8250df", width: 1.2 }, { label: "θ̇", stroke: "#bc4c00", width: 1.2 }], []),
  };
  function redraw() {
    state.dirty = false;
    const span = parseFloat($("span").value);
    const tEnd = cols.t.length ? cols.t[cols.t.length - 1] : 0;
    let i0 = 0;
    while (i0 < cols.t.length && cols.t[i0] < tEnd - span) i0++;
    if (i0 > 0) for (const k in cols) cols[k].splice(0, i0);
    charts.theta.setData([cols.t, cols.theta]);
    charts.x.setData([cols.t, cols.x]);
    charts.u.setData([cols.t, cols.u]);
    if ($("show-rates").checked) charts.rates.setData([cols.t, cols.xdot, cols.thetadot]);
    if (state.oldestNew) {           // the oldest frame this draw shows first: its wait is the longest
      window.__dash.latencies.push(Date.now() - state.oldestNew[1]);
      if (window.__dash.latencies.length > 20000) window.__dash.latencies.shift();
      state.oldestNew = null;
    }
  }
  function frame() { if (state.dirty) redraw(); requestAnimationFrame(frame); }
  requestAnimationFrame(frame);
  window.addEventListener("resize", () => {
    for (const k in charts) charts[k].setSize({ width: $("chart-theta").clientWidth, height: 170 });
  });
  $("show-rates").addEventListener("change", (e) => {
    $("chart-rates").classList.toggle("hidden", !e.target.checked);
    charts.rates.setSize({ width: $("chart-theta").clientWidth, height: 170 });
  });

  // ---- state ---------------------------------------------------------------------------------------------
  function showState(row) {
    const sName = state.states[row[7]] || String(row[7]);
    const fName = state.faults[row[8]] || String(row[8]);
    const el = $("state");
    el.textContent = sName;
    el.className = sName;
    $("fault").textContent = row[8] ? "FAULT " + fName : "";
    window.__dash.lastState = sName;
    window.__dash.lastFault = fName;
    const cw = state.params.capture_window;
    if (sName === "ARMED" && typeof cw === "number") {
      const d = Math.abs(row[4]) - cw;
      $("window").textContent = d > 0 ? `θ ${row[4].toFixed(4)} rad: ${d.toFixed(4)} rad outside the capture window ±${cw}`
                                      : `θ ${row[4].toFixed(4)} rad: inside the capture window ±${cw}, releasing catches`;
    } else {
      $("window").textContent = "";
    }
  }
  function onRows(rows) {
    for (const r of rows) {
      cols.t.push(r[0] * TICK_S); cols.x.push(r[2]); cols.xdot.push(r[3]); cols.theta.push(r[4]);
      cols.thetadot.push(r[5]); cols.u.push(r[6]);
    }
    if (cols.t.length > MAX_POINTS) for (const k in cols) cols[k].splice(0, cols.t.length - MAX_POINTS);
    window.__dash.frames += rows.length;
    state.rateN += rows.length;
    const now = performance.now();
    if (now - state.rateT0 > 1000) {
      $("rate").textContent = `${(1000 * state.rateN / (now - state.rateT0)).toFixed(0)} Hz`;
      state.rateT0 = now; state.rateN = 0;
    }
    if (rows.length) {
      if (!state.oldestNew) state.oldestNew = rows[0];
      state.lastRow = rows[rows.length - 1]; showState(state.lastRow);
    }
    state.dirty = true;
  }
  function showSummary(s) {
    $("link").textContent = `${s.port} — ${s.connected ? "connected" : s.link} — firmware ${s.firmware_version || "?"}`
      + ` — ${s.clients} client(s), ${s.dashboards} dashboard(s)` + (s.heartbeat_ms ? ` — heartbeat ${s.heartbeat_ms} ms` : "");
  }
  function addEvent(ev) {
    const li = document.createElement("li");
    li.className = ev.kind;
    li.textContent = `${ev.tick != null ? (ev.tick * TICK_S).toFixed(2) + " s" : ""} ${ev.source}: ${ev.text}`;
    const list = $("events");
    list.insertBefore(li, list.firstChild);
    while (list.children.length > 200) list.removeChild(list.lastChild);
  }

  // ---- parameters -------------------------------------------------------------------------------------------
  function buildParams() {
    const body = $("params").querySelector("tbody");
    body.innerHTML = "";
    for (const p of state.table.filter((p) => p.live)) {
      const tr = document.createElement("tr");
      tr.dataset.name = p.name;
      tr.innerHTML = `<td title="${p.description.replace(/"/g, "&quot;")}">${p.name}</td>`
        + `<td><input name="${p.name}" data-testid="param-${p.name}"></td>`
        + `<td><button data-testid="set-${p.name}">set</button></td><td class="answer" data-testid="answer-${p.name}"></td>`;
      const input = tr.querySelector("input");
      input.value = fmt(state.params[p.name]);
      tr.querySelector("button").addEventListener("click", () => setParam(p.name, input.value, tr));
      input.addEventListener("keydown", (e) => { if (e.key === "Enter") setParam(p.name, input.value, tr); });
      body.appendChild(tr);
    }
  }
  function fmt(v) { return (typeof v === "number") ? String(Number(v.toPrecision(7))) : ""; }
  async function setParam(name, value, tr) {
    const cell = tr.querySelector(".answer");
    cell.textContent = "…"; cell.className = "answer";
    const r = await post("/api/param", { name, value });
    if (r.ok) {
      cell.textContent = `board has ${fmt(r.value)}`; cell.className = "answer accepted";
      state.params[name] = r.value; tr.querySelector("input").value = fmt(r.value);
    } else {
      cell.textContent = (r.reason || r.error) + (r.value !== undefined ? ` (board keeps ${fmt(r.value)})` : "");
      cell.className = "answer refused";
    }
  }

  // ---- requests ----------------------------------------------------------------------------------------------
  async function post(path, body) {
    try {
      const resp = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" },
                                       body: JSON.stringify(body), credentials: "same-origin" });
      return await resp.json();
    } catch (e) {
      return { ok: false, error: "no answer from the server: " + e };
    }
  }
  async function command(cmd) {
    const t0 = Date.now();
    const r = await post("/api/command", { cmd });
    const el = $("answer");
    el.className = r.ok ? "ok" : "";
    el.textContent = r.ok ? `${cmd.toUpperCase()} accepted (${Date.now() - t0} ms)` : `${r.error}: ${r.reason || ""}`;
    return r;
  }
  window.__dash.command = command;
  for (const b of document.querySelectorAll("button[data-cmd]")) {
    b.addEventListener("click", () => {
      if (b.dataset.cmd === "stop") window.__dash.stopPressedAt = Date.now();
      command(b.dataset.cmd);
    });
  }
  document.addEventListener("keydown", (e) => {          // Escape is STOP from anywhere on the page
    if (e.key === "Escape") { window.__dash.stopPressedAt = Date.now(); command("stop"); }
  });

  // ---- logs ----------------------------------------------------------------------------------------------------
  async function refreshLogs() {
    const r = await (await fetch("/api/logs", { credentials: "same-origin" })).json();
    const list = $("log-list");
    list.innerHTML = "";
    for (const l of (r.logs || []).slice(0, 10)) {
      const a = document.createElement("a");
      a.href = `/api/logs/${encodeURIComponent(l.name)}`; a.textContent = `${l.name} (${(l.bytes / 1024).toFixed(0)} kB)`;
      list.appendChild(a);
    }
  }
  function showLog(log) {
    $("log-status").textContent = log.recording ? `recording ${log.recording}` : (log.last ? `last: ${log.last}` : "");
  }
  $("log-start").addEventListener("click", async () => {
    const r = await post("/api/log/start", { name: $("log-name").value || null });
    $("log-status").textContent = r.ok ? `recording ${r.name}` : r.error;
  });
  $("log-stop").addEventListener("click", async () => {
    const r = await post("/api/log/stop", {});
    if (!r.ok) { $("log-status").textContent = r.error; return; }
    $("log-status").textContent = `saved ${r.name}: ${r.frames} frames, ${r.events} events, ${r.board_seconds} s`;
    $("log-plot").src = `/api/logs/${encodeURIComponent(r.name)}/plot.png?${Date.now()}`;
    refreshLogs();
  });

  // ---- the websocket ---------------------------------------------------------------------------------------------
  function connect() {
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
    ws.onmessage = (m) => {
      const msg = JSON.parse(m.data);
      if (msg.type === "tel") onRows(msg.rows);
      else if (msg.type === "event") addEvent(msg.event);
      else if (msg.type === "summary") { showSummary(msg.summary); showLog(msg.log); Object.assign(state.params, msg.params); }
      else if (msg.type === "hello") {
        state.table = msg.table; state.params = msg.params; state.states = msg.states; state.faults = msg.faults;
        buildParams(); showSummary(msg.summary); showLog(msg.log);
        for (const ev of msg.events) addEvent(ev);
        refreshLogs();
      }
    };
    ws.onclose = () => { $("link").textContent = "server connection lost; retrying…"; setTimeout(connect, 1000); };
  }
  connect();
})();

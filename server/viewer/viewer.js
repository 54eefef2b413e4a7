// The map server's viewer: the maps, one map's experience graph on a canvas (pan, zoom,
// levels of detail), its robots live, loop closures as they happen, and a landmark's
// template on a click. It speaks the server's JSON API (/api, the gRPC calls' JSON form)
// and follows WatchMap's protocol: on a resync, fetch the graph, then apply the events.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const canvas = $("canvas");
  const ctx = canvas.getContext("2d");
  const COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2", "#8c564b"];
  // Above this many experiences on screen, they are drawn as a density raster (one pixel
  // per experience, binned) instead of one dot and line each: the frame time then grows
  // with the pixels, not the map.
  const DETAIL_LIMIT = 8000;
  const TRAIL = 400;      // poses kept per robot: its recent path
  const FLASH_MS = 2000;  // how long a new loop closure flashes

  let token = sessionStorage.getItem("ratslam-token") || "";
  const fromHash = new URLSearchParams(location.hash.slice(1)).get("token");
  if (fromHash !== null) {
    token = fromHash;
    sessionStorage.setItem("ratslam-token", token);
    history.replaceState(null, "", location.pathname + location.search);  // out of the address bar
  }

  // The map on screen.
  let map = null;
  const graph = { xs: [], ys: [], landmark: [], version: [], from: [], to: [], loop: [], landmarks: 0, mapVersion: 0 };
  const sessions = new Map();  // session id -> {name, colour, pose, trail, live}
  let flashes = [];            // {from, to, t}
  // Until the user pans or zooms, the view follows the map as it grows.
  let view = { scale: 1, ox: 0, oy: 0, fitted: false, user: false };
  let dirty = true;
  let watchAbort = null;
  const frameTimes = [];

  // What the browser test reads.
  window.ratslamViewer = {
    get map() { return map; },
    get experiences() { return graph.xs.length; },
    drawnExperiences: 0,
    drawnLinks: 0,
    sessions,
    frameTimes,
    selected: null,
    screenOf(id) { return { x: view.ox + view.scale * graph.xs[id], y: view.oy - view.scale * graph.ys[id] }; },
    canvasRect() { const r = canvas.getBoundingClientRect(); return { left: r.left, top: r.top }; },
    // Draws again on the next frame (a measurement's hook), zoomed by `zoom` about the centre.
    redraw(zoom) {
      if (zoom) {
        const cx = canvas.clientWidth / 2, cy = canvas.clientHeight / 2;
        view.ox = cx - zoom * (cx - view.ox); view.oy = cy - zoom * (cy - view.oy); view.scale *= zoom;
        view.user = true;
      }
      dirty = true;
    },
  };

  function status(text) { $("status").textContent = text || ""; }

  async function api(path, asBlob) {
    const headers = token ? { Authorization: "Bearer " + token } : {};
    const res = await fetch("/api" + path, { headers });
    if (res.status === 401) {
      $("login").hidden = false;
      throw new Error("this server wants an access token");
    }
    if (!res.ok) {
      let message = res.statusText;
      try { message = (await res.json()).message; } catch (e) { /* not JSON */ }
      throw new Error(message);
    }
    return asBlob ? res.blob() : res.json();
  }

  // ------------------------------------------------------------------ maps and stats
  async function loadMaps() {
    const list = await api("/maps");
    const ul = $("maps");
    ul.replaceChildren();
    for (const m of list.maps || []) {
      const li = document.createElement("li");
      li.dataset.map = m.name;
      li.classList.toggle("current", m.name === map);
      li.textContent = m.name;
      const small = document.createElement("small");
      small.textContent = `${m.openSessionCount} open sessions, updated ${m.updatedAt}`;
      li.append(small);
      li.addEventListener("click", () => openMap(m.name));
      ul.append(li);
      api(`/maps/${encodeURIComponent(m.name)}/stats`).then((s) => {
        small.textContent = `${s.landmarks} landmarks, ${s.experiences} experiences, ${m.openSessionCount} open`;
      }).catch(() => {});
    }
    if (!list.maps || list.maps.length === 0) status("no maps yet");
    const wanted = new URLSearchParams(location.search).get("map");
    if (!map && list.maps && list.maps.length) openMap(wanted || list.maps[0].name);
  }

  function showStats(s) {
    $("stats").hidden = false;
    const rows = [
      ["landmarks", s.landmarks], ["experiences", s.experiences], ["links", s.links], ["places", s.places || 0],
      ["open sessions", s.openSessions],
      ["thresholds", `s_c ${Number(s.createThreshold).toFixed(4)}, s_m ${Number(s.recognizeThreshold).toFixed(4)}` +
        (s.adaptiveThresholds ? ` (adaptive, ${s.thresholdSamples} samples)` : "")],
      ["version", graph.mapVersion],
    ];
    const dl = $("stats-list");
    dl.replaceChildren();
    for (const [k, v] of rows) {
      const dt = document.createElement("dt"); dt.textContent = k;
      const dd = document.createElement("dd"); dd.textContent = v; dd.dataset.stat = k;
      dl.append(dt, dd);
    }
  }

  // ------------------------------------------------------------------ the graph
  function resetGraph() {
    for (const k of ["xs", "ys", "landmark", "version", "from", "to", "loop"]) graph[k] = [];
    graph.landmarks = 0;
    graph.mapVersion = 0;
  }

  // Each fetch has a number: a fetch overtaken by a later one (a second resync, another
  // map) stops and leaves the graph to it.
  let fetchGeneration = 0;

  async function fetchGraph() {
    const generation = ++fetchGeneration;
    const pages = [];
    let tokenParam = "";
    do {
      const page = await api(`/maps/${encodeURIComponent(map)}/graph?page_size=20000` +
        (tokenParam ? `&page_token=${encodeURIComponent(tokenParam)}` : ""));
      if (generation !== fetchGeneration) return false;
      pages.push(page);
      tokenParam = page.nextPageToken;
    } while (tokenParam);
    resetGraph();
    for (const page of pages) {
      const v = Number(page.mapVersion);
      for (const e of page.experiences || []) {
        graph.xs.push(e.pose.x); graph.ys.push(e.pose.y); graph.landmark.push(Number(e.landmarkId)); graph.version.push(v);
      }
      for (const l of page.links || []) { graph.from.push(Number(l.from)); graph.to.push(Number(l.to)); graph.loop.push(!!l.loopClosure); }
      graph.landmarks += (page.landmarks || []).length;
      graph.mapVersion = Math.max(graph.mapVersion, v);
    }
    if (!view.user) fit();
    dirty = true;
    return true;
  }

  function apply(event) {
    const v = Number(event.mapVersion);
    for (const e of event.newExperiences || []) {
      const id = Number(e.id);
      if (id < graph.xs.length) continue;  // the graph has it
      graph.xs.push(e.pose.x); graph.ys.push(e.pose.y); graph.landmark.push(Number(e.landmarkId)); graph.version.push(v);
    }
    for (const l of event.newLinks || []) {
      const id = Number(l.id);
      if (id < graph.from.length) continue;
      graph.from.push(Number(l.from)); graph.to.push(Number(l.to)); graph.loop.push(!!l.loopClosure);
      if (l.loopClosure) flashes.push({ from: Number(l.from), to: Number(l.to), t: performance.now() });
    }
    for (const l of event.newLandmarks || []) graph.landmarks = Math.max(graph.landmarks, Number(l.id) + 1);
    const ids = event.movedIds || [];
    for (let i = 0; i < ids.length; ++i) {
      const id = Number(ids[i]);
      if (id >= graph.xs.length || v <= graph.version[id]) continue;
      graph.xs[id] = event.movedX[i]; graph.ys[id] = event.movedY[i]; graph.version[id] = v;
    }
    for (const c of event.sessionChanges || []) {
      const s = session(c.sessionId, c.clientName);
      s.live = c.opened;
    }
    for (const p of event.sessions || []) {
      const s = session(p.sessionId, p.clientName);
      s.live = true;
      s.pose = p.pose;
      s.localisation = p.localisation;
      s.confidence = p.confidence || 0;
      s.trail.push([p.pose.x, p.pose.y]);
      if (s.trail.length > TRAIL) s.trail.splice(0, s.trail.length - TRAIL);
      const kind = p.landmark && p.landmark.kind;
      if (kind === "KIND_CREATED" || kind === "KIND_MATCHED") landmarkEvent(s, p);
    }
    graph.mapVersion = Math.max(graph.mapVersion, v);
    if (!view.user && (event.newExperiences || []).length) fit();
    if (event.stats) showStats(event.stats);
    showSessions();
    dirty = true;
  }

  function session(id, name) {
    let s = sessions.get(id);
    if (!s) {
      s = { name, colour: COLOURS[sessions.size % COLOURS.length], pose: null, trail: [], live: true };
      sessions.set(id, s);
    }
    return s;
  }

  function showSessions() {
    $("sessions-box").hidden = sessions.size === 0;
    const ul = $("sessions");
    ul.replaceChildren();
    for (const [id, s] of sessions) {
      const li = document.createElement("li");
      li.style.setProperty("--colour", s.colour);
      const where = s.pose ? ` at (${s.pose.x.toFixed(1)}, ${s.pose.y.toFixed(1)})` : "";
      // A localisation session on a map with places says whether it knows where it is.
      const place = s.localisation && s.localisation !== "LOCALISATION_UNSPECIFIED"
        ? `, ${s.localisation.slice(13).toLowerCase()} (confidence ${s.confidence.toFixed(2)})` : "";
      li.textContent = `${s.name} (session ${id}) ${s.live ? "streaming" : "ended"}${where}${place}`;
      if (place) li.dataset.localisation = s.localisation.slice(13).toLowerCase();
      ul.append(li);
    }
  }

  function landmarkEvent(s, p) {
    $("events-box").hidden = false;
    const ol = $("events");
    const li = document.createElement("li");
    const created = p.landmark.kind === "KIND_CREATED";
    li.className = created ? "created" : "matched";
    li.textContent = `${s.name}: ${created ? "created" : "matched"} landmark ${p.landmark.id}` +
      (created ? "" : ` at ${Number(p.landmark.distance).toFixed(3)}`);
    ol.prepend(li);
    while (ol.children.length > 50) ol.lastChild.remove();
  }

  // ------------------------------------------------------------------ the watch
  async function watch() {
    if (watchAbort) watchAbort.abort();
    const abort = new AbortController();
    watchAbort = abort;
    const headers = token ? { Authorization: "Bearer " + token } : {};
    const res = await fetch(`/api/maps/${encodeURIComponent(map)}/watch`, { headers, signal: abort.signal });
    if (!res.ok) throw new Error(`watching the map: ${res.status} ${res.statusText}`);
    const reader = res.body.getReader();
    const decoder = new TextDecoder();
    let buffer = "";
    let fetching = null;  // while the graph is fetched, events wait here
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      buffer += decoder.decode(value, { stream: true });
      let end;
      while ((end = buffer.indexOf("\n\n")) >= 0) {
        const block = buffer.slice(0, end);
        buffer = buffer.slice(end + 2);
        if (block.startsWith(":")) continue;  // keep-alive
        if (block.startsWith("event: end")) {
          const data = JSON.parse(block.slice(block.indexOf("data: ") + 6));
          status(`the watch ended: ${data.code} ${data.message}`);
          return;
        }
        if (!block.startsWith("data: ")) continue;
        const event = JSON.parse(block.slice(6));
        if (event.resync) {
          const waiting = [];
          fetching = waiting;
          if (event.stats) showStats(event.stats);
          fetchGraph().then((current) => {
            if (!current || fetching !== waiting) return;  // a later resync's fetch applies its own
            for (const e of waiting) apply(e);
            fetching = null;
          }).catch((e) => status(e.message));
        } else if (fetching) {
          fetching.push(event);
        } else {
          apply(event);
        }
      }
    }
  }

  async function openMap(name) {
    ++fetchGeneration;  // a fetch for the map before is void
    map = name;
    view.fitted = false;
    view.user = false;
    sessions.clear();
    flashes = [];
    resetGraph();
    $("map-name").textContent = name;
    for (const li of $("maps").children) li.classList.toggle("current", li.dataset.map === name);
    $("landmark").hidden = true;
    try {
      showStats(await api(`/maps/${encodeURIComponent(name)}/stats`));
      watch().catch((e) => { if (e.name !== "AbortError") status(e.message); });
    } catch (e) {
      status(e.message);
    }
  }

  // ------------------------------------------------------------------ drawing
  function fit() {
    const n = graph.xs.length;
    if (n === 0) return;
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (let i = 0; i < n; ++i) {
      x0 = Math.min(x0, graph.xs[i]); x1 = Math.max(x1, graph.xs[i]);
      y0 = Math.min(y0, graph.ys[i]); y1 = Math.max(y1, graph.ys[i]);
    }
    const w = canvas.clientWidth, h = canvas.clientHeight;
    view.scale = 0.9 * Math.min(w / Math.max(x1 - x0, 1), h / Math.max(y1 - y0, 1));
    view.ox = w / 2 - view.scale * (x0 + x1) / 2;
    view.oy = h / 2 + view.scale * (y0 + y1) / 2;
    view.fitted = true;
  }

  function resize() {
    const dpr = window.devicePixelRatio || 1;
    canvas.width = Math.round(canvas.clientWidth * dpr);
    canvas.height = Math.round(canvas.clientHeight * dpr);
    dirty = true;
  }

  function draw(now) {
    const t0 = performance.now();
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.width, h = canvas.height;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#fbfbf9";
    ctx.fillRect(0, 0, w, h);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const s = view.scale, ox = view.ox, oy = view.oy;
    const X = (x) => ox + s * x, Y = (y) => oy - s * y;
    const n = graph.xs.length, cw = canvas.clientWidth, ch = canvas.clientHeight;
    let visible = 0;
    for (let i = 0; i < n; ++i) {
      const x = X(graph.xs[i]), y = Y(graph.ys[i]);
      if (x >= 0 && x < cw && y >= 0 && y < ch) ++visible;
    }
    let drawnLinks = 0;
    if (visible <= DETAIL_LIMIT) {
      // Detail: every link a line, every experience a dot.
      ctx.lineWidth = 1;
      ctx.strokeStyle = "#8a8a8a";
      ctx.beginPath();
      for (let i = 0; i < graph.from.length; ++i) {
        if (graph.loop[i]) continue;
        const a = graph.from[i], b = graph.to[i];
        const xa = X(graph.xs[a]), ya = Y(graph.ys[a]), xb = X(graph.xs[b]), yb = Y(graph.ys[b]);
        // Off screen at both ends, to one side: not drawn.
        if ((xa < 0 && xb < 0) || (xa > cw && xb > cw) || (ya < 0 && yb < 0) || (ya > ch && yb > ch)) continue;
        ctx.moveTo(xa, ya);
        ctx.lineTo(xb, yb);
        ++drawnLinks;
      }
      ctx.stroke();
      ctx.fillStyle = "#333";
      const r = Math.max(1.5, Math.min(3, s * 0.5));
      for (let i = 0; i < n; ++i) {
        const x = X(graph.xs[i]), y = Y(graph.ys[i]);
        if (x >= -r && x <= cw + r && y >= -r && y <= ch + r) ctx.fillRect(x - r / 2, y - r / 2, r, r);
      }
    } else {
      // Density: experiences binned into device pixels, darker where more fall.
      const image = ctx.createImageData(w, h);
      const counts = new Uint16Array(w * h);
      for (let i = 0; i < n; ++i) {
        const px = Math.floor(dpr * X(graph.xs[i])), py = Math.floor(dpr * Y(graph.ys[i]));
        if (px >= 0 && px < w && py >= 0 && py < h) counts[py * w + px]++;
      }
      const d = image.data;
      for (let p = 0; p < counts.length; ++p) {
        const c = counts[p];
        const v = c === 0 ? 251 : Math.max(0, 140 - 25 * c);
        d[4 * p] = v; d[4 * p + 1] = v; d[4 * p + 2] = c === 0 ? 249 : v; d[4 * p + 3] = 255;
      }
      ctx.setTransform(1, 0, 0, 1, 0, 0);
      ctx.putImageData(image, 0, 0);
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    }
    // Loop closures, always: they are what a map is for.
    ctx.strokeStyle = "rgba(214, 39, 40, 0.55)";
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    for (let i = 0; i < graph.from.length; ++i) {
      if (!graph.loop[i]) continue;
      const a = graph.from[i], b = graph.to[i];
      ctx.moveTo(X(graph.xs[a]), Y(graph.ys[a]));
      ctx.lineTo(X(graph.xs[b]), Y(graph.ys[b]));
      ++drawnLinks;
    }
    ctx.stroke();
    // New ones flash.
    flashes = flashes.filter((f) => now - f.t < FLASH_MS);
    for (const f of flashes) {
      const a = 1 - (now - f.t) / FLASH_MS;
      ctx.strokeStyle = `rgba(255, 140, 0, ${a})`;
      ctx.lineWidth = 6 * a + 1;
      ctx.beginPath();
      ctx.arc(X(graph.xs[f.to]), Y(graph.ys[f.to]), 6 + 20 * (1 - a), 0, 2 * Math.PI);
      ctx.stroke();
    }
    // Robots: trail and pose.
    for (const r of sessions.values()) {
      if (r.trail.length > 1) {
        ctx.strokeStyle = r.colour;
        ctx.globalAlpha = r.live ? 0.8 : 0.3;
        ctx.lineWidth = 2;
        ctx.beginPath();
        ctx.moveTo(X(r.trail[0][0]), Y(r.trail[0][1]));
        for (const [x, y] of r.trail) ctx.lineTo(X(x), Y(y));
        ctx.stroke();
        ctx.globalAlpha = 1;
      }
      if (r.pose && r.live) {
        const x = X(r.pose.x), y = Y(r.pose.y), th = r.pose.theta;
        ctx.fillStyle = r.colour;
        ctx.beginPath();
        ctx.moveTo(x + 12 * Math.cos(th), y - 12 * Math.sin(th));
        ctx.lineTo(x + 6 * Math.cos(th + 2.5), y - 6 * Math.sin(th + 2.5));
        ctx.lineTo(x + 6 * Math.cos(th - 2.5), y - 6 * Math.sin(th - 2.5));
        ctx.closePath();
        ctx.fill();
      }
    }
    const sel = window.ratslamViewer.selected;
    if (sel !== null && sel < n) {
      ctx.strokeStyle = "#1f3fff";
      ctx.lineWidth = 2;
      ctx.strokeRect(X(graph.xs[sel]) - 6, Y(graph.ys[sel]) - 6, 12, 12);
    }
    window.ratslamViewer.drawnExperiences = n;
    window.ratslamViewer.drawnLinks = drawnLinks;
    frameTimes.push(performance.now() - t0);
    if (frameTimes.length > 120) frameTimes.shift();
  }

  function frame(now) {
    if (dirty || flashes.length) {
      dirty = false;
      draw(now);
    }
    requestAnimationFrame(frame);
  }

  // ------------------------------------------------------------------ input
  let drag = null;
  canvas.addEventListener("mousedown", (e) => {
    drag = { x: e.clientX, y: e.clientY, ox: view.ox, oy: view.oy, moved: false };
    canvas.classList.add("dragging");
  });
  window.addEventListener("mousemove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = view.user = true;
    view.ox = drag.ox + dx; view.oy = drag.oy + dy;
    dirty = true;
  });
  window.addEventListener("mouseup", (e) => {
    canvas.classList.remove("dragging");
    const click = drag && !drag.moved;
    drag = null;
    if (click) pick(e);
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const r = canvas.getBoundingClientRect();
    const mx = e.clientX - r.left, my = e.clientY - r.top;
    const k = Math.exp(-e.deltaY * 0.0015);
    view.ox = mx - k * (mx - view.ox);
    view.oy = my - k * (my - view.oy);
    view.scale *= k;
    view.user = true;
    dirty = true;
  }, { passive: false });

  // The experience nearest the click, within 10 pixels: its landmark.
  async function pick(e) {
    const r = canvas.getBoundingClientRect();
    const mx = e.clientX - r.left, my = e.clientY - r.top;
    let best = -1, bestD = 100;
    for (let i = 0; i < graph.xs.length; ++i) {
      const dx = view.ox + view.scale * graph.xs[i] - mx, dy = view.oy - view.scale * graph.ys[i] - my;
      const d = dx * dx + dy * dy;
      if (d < bestD) { bestD = d; best = i; }
    }
    if (best < 0) return;
    window.ratslamViewer.selected = best;
    dirty = true;
    const id = graph.landmark[best];
    try {
      const lm = await api(`/maps/${encodeURIComponent(map)}/landmarks/${id}`);
      const png = await api(`/maps/${encodeURIComponent(map)}/landmarks/${id}.png`, true);
      const img = $("landmark-image");
      if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
      img.src = URL.createObjectURL(png);
      $("landmark").hidden = false;
      $("landmark-title").textContent = `Landmark ${id} (experience ${best})`;
      const dl = $("landmark-stats");
      dl.replaceChildren();
      for (const [k, v] of [["template", `${lm.width} x ${lm.height} cells`],
        ["experiences", lm.landmark.experiences], ["mean intensity", Number(lm.landmark.meanIntensity).toFixed(3)]]) {
        const dt = document.createElement("dt"); dt.textContent = k;
        const dd = document.createElement("dd"); dd.textContent = v;
        dl.append(dt, dd);
      }
    } catch (err) {
      status(err.message);
    }
  }

  $("login").addEventListener("submit", (e) => {
    e.preventDefault();
    token = $("token").value;
    sessionStorage.setItem("ratslam-token", token);
    $("login").hidden = true;
    status("");
    loadMaps().catch((err) => status(err.message));
  });

  window.addEventListener("resize", resize);
  resize();
  requestAnimationFrame(frame);
  loadMaps().catch((err) => status(err.message));
  setInterval(() => loadMaps().catch(() => {}), 10000);
})();

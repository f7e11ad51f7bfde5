// tapmap's operator page: the occupancy grid, the material markers in the paper's colours, the
// robot, its tour, the services alive and the taps done/left, live from the dashboard's
// server-sent events. No framework and no build step: the dashboard binary embeds this file.
"use strict";

const page = {
  version: 0,
  mapSeq: 0,
  markers: new Map(), // tap_id -> marker
  legend: new Map(), // class name -> colour
  grid: null, // geometry
  gridImage: null, // HTMLImageElement of the grid version shown
  pose: null,
  progress: null,
  alive: [],
  events: 0,
  connected: false,
  lastEventMs: 0,
  selected: null,
};

const canvas = document.getElementById("map");
const ctx = canvas.getContext("2d");
const $ = (id) => document.getElementById(id);

// The view: map frame (x right, y up) to canvas pixels, fitted to the grid.
function view() {
  const width = canvas.clientWidth, height = canvas.clientHeight;
  const g = page.grid;
  if (!g) return { scale: 40, x0: 0, y0: 0, width, height, ox: width / 2, oy: height / 2 };
  const w = g.width * g.resolution_m, h = g.height * g.resolution_m;
  const scale = Math.min(width / w, height / h) * 0.96;
  const ox = (width - w * scale) / 2, oy = (height - h * scale) / 2;
  return { scale, x0: g.origin_x_m, y0: g.origin_y_m, w, h, width, height, ox, oy };
}

function toScreen(v, x, y) {
  return [v.ox + (x - v.x0) * v.scale, v.oy + (v.h - (y - v.y0)) * v.scale];
}

function draw() {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  const v = view();
  if (page.grid && page.gridImage && page.gridImage.complete) {
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(page.gridImage, v.ox, v.oy, v.w * v.scale, v.h * v.scale);
  }
  // The tour still to go, from the robot through the tap points left.
  const tour = page.progress ? page.progress.tour_left || [] : [];
  if (page.pose && (tour.length || (page.progress && page.progress.frontier_goal))) {
    ctx.save();
    ctx.setLineDash([6, 4]);
    ctx.strokeStyle = "#ff9800";
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.moveTo(...toScreen(v, page.pose.x_m, page.pose.y_m));
    for (const p of tour) ctx.lineTo(...toScreen(v, p.x_m, p.y_m));
    const goal = page.progress.frontier_goal;
    if (goal) ctx.lineTo(...toScreen(v, goal.x_m, goal.y_m));
    ctx.stroke();
    ctx.restore();
    for (const p of tour) {
      const [sx, sy] = toScreen(v, p.x_m, p.y_m);
      ctx.strokeStyle = "#ff9800";
      ctx.strokeRect(sx - 3, sy - 3, 6, 6);
    }
    if (goal) {
      const [sx, sy] = toScreen(v, goal.x_m, goal.y_m);
      ctx.fillStyle = "#ff9800";
      ctx.font = "16px sans-serif";
      ctx.fillText("★", sx - 6, sy + 6);
    }
  }
  for (const m of page.markers.values()) {
    const [sx, sy] = toScreen(v, m.x_m, m.y_m);
    ctx.beginPath();
    ctx.arc(sx, sy, m.tap_id === page.selected ? 8 : 5.5, 0, 2 * Math.PI);
    ctx.fillStyle = m.color || page.legend.get(m.label) || "#fff";
    ctx.fill();
    ctx.lineWidth = m.tap_id === page.selected ? 2.5 : 1;
    ctx.strokeStyle = m.tap_id === page.selected ? "#fff" : "#000";
    ctx.stroke();
  }
  if (page.pose) {
    const [sx, sy] = toScreen(v, page.pose.x_m, page.pose.y_m);
    const r = Math.max(8, 0.2 * v.scale);
    const yaw = page.pose.yaw_rad;
    ctx.save();
    ctx.translate(sx, sy);
    ctx.rotate(-yaw); // screen y points down: counter-clockwise yaw turns the other way
    ctx.beginPath();
    ctx.moveTo(r, 0);
    ctx.lineTo(-r * 0.7, r * 0.6);
    ctx.lineTo(-r * 0.7, -r * 0.6);
    ctx.closePath();
    ctx.fillStyle = "#00e5ff";
    ctx.fill();
    ctx.strokeStyle = "#003b44";
    ctx.stroke();
    ctx.restore();
  }
}

let drawQueued = false;
function redraw() {
  if (drawQueued) return;
  drawQueued = true;
  requestAnimationFrame(() => {
    drawQueued = false;
    draw();
  });
}

function showGrid(grid) {
  page.grid = grid;
  if (!grid) return;
  const image = new Image();
  image.onload = () => {
    // Only show it if no newer grid was asked for meanwhile.
    if (page.grid && page.grid.version === grid.version) {
      page.gridImage = image;
      redraw();
    }
  };
  image.src = "api/grid.png?v=" + grid.version;
}

function showProgress() {
  const p = page.progress;
  if (!p) return;
  $("phase").textContent = p.phase;
  $("taps-done").textContent = p.taps_done;
  $("taps-left").textContent = p.taps_left;
  $("taps-skipped").textContent = p.taps_skipped + " / " + p.taps_retried;
  $("round").textContent = p.round;
  $("detail-line").textContent = p.detail;
}

function showAlive() {
  const list = $("alive");
  list.replaceChildren(
    ...page.alive.map((name) => {
      const li = document.createElement("li");
      li.dataset.service = name;
      const dot = document.createElement("span");
      dot.className = "dot";
      li.append(dot, document.createTextNode(name));
      return li;
    }),
  );
}

function showCounts() {
  $("marker-count").textContent = page.markers.size;
  $("map-seq").textContent = page.mapSeq;
}

function showLegend(legend) {
  page.legend = new Map(legend.map((entry) => [entry.name, entry.color]));
  $("legend").replaceChildren(
    ...legend.map((entry) => {
      const li = document.createElement("li");
      const swatch = document.createElement("span");
      swatch.className = "swatch";
      swatch.style.background = entry.color;
      li.append(swatch, document.createTextNode(entry.name));
      return li;
    }),
  );
}

function onSnapshot(s) {
  page.version = s.version;
  page.mapSeq = s.map_seq;
  page.markers = new Map(s.markers.map((m) => [m.tap_id, m]));
  $("robot-id").textContent = s.robot_id;
  showLegend(s.legend);
  page.pose = s.pose;
  page.progress = s.progress;
  page.alive = s.alive;
  showGrid(s.grid);
  showProgress();
  showAlive();
  showCounts();
  redraw();
}

function fresh(data) {
  // Events older than the snapshot we hold are already in it.
  if (data.version <= page.version) return false;
  page.version = data.version;
  return true;
}

function connect() {
  const source = new EventSource("api/events");
  const seen = () => {
    page.events += 1;
    page.lastEventMs = Date.now();
  };
  source.onopen = () => {
    page.connected = true;
    showLink();
  };
  source.onerror = () => {
    // EventSource reconnects by itself; the next snapshot brings the page up to date.
    page.connected = false;
    showLink();
  };
  source.addEventListener("snapshot", (e) => {
    seen();
    onSnapshot(JSON.parse(e.data));
  });
  source.addEventListener("markers", (e) => {
    seen();
    const d = JSON.parse(e.data);
    if (!fresh(d)) return;
    if (d.legend) showLegend(d.legend);
    if (d.reset) page.markers.clear();
    for (const m of d.markers) page.markers.set(m.tap_id, m);
    page.mapSeq = d.map_seq;
    showCounts();
    redraw();
  });
  source.addEventListener("pose", (e) => {
    seen();
    const d = JSON.parse(e.data);
    if (!fresh(d)) return;
    page.pose = d;
    redraw();
  });
  source.addEventListener("progress", (e) => {
    seen();
    const d = JSON.parse(e.data);
    if (!fresh(d)) return;
    page.progress = d;
    showProgress();
    redraw();
  });
  source.addEventListener("alive", (e) => {
    seen();
    const d = JSON.parse(e.data);
    if (!fresh(d)) return;
    page.alive = d.alive;
    showAlive();
  });
  source.addEventListener("grid", (e) => {
    seen();
    const d = JSON.parse(e.data);
    if (!fresh(d)) return;
    showGrid(d);
  });
}

function showLink() {
  const link = $("link");
  const age = page.lastEventMs ? (Date.now() - page.lastEventMs) / 1000 : null;
  if (!page.connected) {
    link.className = "link down";
    link.textContent = "dashboard unreachable: reconnecting…";
  } else {
    link.className = "link up";
    link.textContent = age === null ? "live" : "live · last change " + age.toFixed(0) + " s ago";
  }
}

async function select(tapId) {
  page.selected = tapId;
  redraw();
  const panel = $("tap-panel");
  const response = await fetch("api/taps/" + encodeURIComponent(tapId));
  if (!response.ok) return;
  const tap = await response.json();
  $("tap-id").textContent = tap.tap_id;
  $("tap-label").textContent = tap.label;
  $("tap-label").style.color = page.legend.get(tap.label) || "";
  $("tap-where").textContent = "at (" + tap.x_m.toFixed(2) + ", " + tap.y_m.toFixed(2) + ") m";
  $("tap-truth").textContent = tap.ground_truth ? "simulated truth: " + tap.ground_truth : "";
  $("tap-probabilities").replaceChildren(
    ...tap.probabilities.map(([name, p]) => {
      const row = document.createElement("tr");
      const label = document.createElement("td");
      label.textContent = name;
      const bar = document.createElement("td");
      bar.className = "bar";
      const fill = document.createElement("span");
      fill.style.width = (100 * p).toFixed(1) + "%";
      fill.style.background = page.legend.get(name) || "#8ab";
      bar.append(fill);
      const value = document.createElement("td");
      value.textContent = p.toFixed(3);
      row.append(label, bar, value);
      return row;
    }),
  );
  $("tap-audio").src = "api/taps/" + encodeURIComponent(tapId) + "/clean.wav";
  panel.hidden = false;
  panel.dataset.tapId = tap.tap_id;
}

canvas.addEventListener("click", (event) => {
  const rect = canvas.getBoundingClientRect();
  const x = event.clientX - rect.left, y = event.clientY - rect.top;
  const v = view();
  let best = null, bestDistance = 10;
  for (const m of page.markers.values()) {
    const [sx, sy] = toScreen(v, m.x_m, m.y_m);
    const d = Math.hypot(sx - x, sy - y);
    if (d < bestDistance) {
      best = m;
      bestDistance = d;
    }
  }
  if (best) select(best.tap_id);
});

window.addEventListener("resize", redraw);
setInterval(showLink, 1000);

// For tests and the browser console: what the page holds, and where a marker is drawn.
window.tapmap = {
  page,
  markerCount: () => page.markers.size,
  screenOf: (tapId) => {
    const m = page.markers.get(tapId);
    if (!m) return null;
    const rect = canvas.getBoundingClientRect();
    const [x, y] = toScreen(view(), m.x_m, m.y_m);
    return { x: rect.left + x, y: rect.top + y };
  },
};

connect();

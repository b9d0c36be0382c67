"""The live view's page: meshcat's viewer beside canvas plots, fed over one websocket.

The page loads meshcat's ``main.min.js`` from the view process (``/main.min.js``) and opens
``/ws``: binary messages are meshcat commands (``viewer.handle_command_bytearray``), text
messages are JSON packets of new log rows for the plots (:mod:`stewart.hil.liveview`). The
plots are plain canvas drawings of the last :data:`WINDOW_SECONDS` (of the run so far while
it is shorter): ball x and y against the reference, the plate angles and the loop's tick
time. A legend names the lines (the run's
labels: a control loop's measured ball and estimate, the emulator's true ball and what it
sends); a channel without a label has no line. ``window.liveView`` holds the last packet
and a function that reads the scene state back (for checks from a browser).
"""

from __future__ import annotations

import html
import json

#: What the page calls the ball (red: the big sphere and its plot lines), the estimate
#: (blue) and the reference (green) of a control loop's run (None: not drawn), and the
#: title of its time plot (the ``tick_time`` channel).
LOOP_LABELS = {"measurement": "measured", "estimate": "estimate", "reference": "reference",
               "tick": "tick time"}
#: Time span shown by the plots [s].
WINDOW_SECONDS = 10.0

PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>@TITLE@</title>
<style>
  body { margin: 0; font: 12px sans-serif; display: flex; height: 100vh; }
  #meshcat-pane { flex: 1 1 55%; position: relative; overflow: hidden; }
  #plots { flex: 1 1 45%; display: flex; flex-direction: column; padding: 4px;
           background: #fafafa; }
  #plots canvas { flex: 1 1 0; width: 100%; min-height: 0; }
  #status, #legend { height: 18px; }
  #legend span { margin-right: 12px; }
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="plots">
  <div id="status">connecting</div>
  <div id="legend"></div>
  <canvas id="plot-x"></canvas><canvas id="plot-y"></canvas>
  <canvas id="plot-angles"></canvas><canvas id="plot-tick"></canvas>
</div>
<script src="main.min.js"></script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var WINDOW = @WINDOW@;
var LABELS = @LABELS@;
var CHANNEL = {mx: "measurement", my: "measurement", ex: "estimate", ey: "estimate",
               rx: "reference", ry: "reference"};
var COLORS = {measurement: "#d62728", estimate: "#1f77b4", reference: "#2ca02c"};
var series = {t: [], mx: [], my: [], ex: [], ey: [], rx: [], ry: [], alpha: [], beta: [],
              tick: []};
var PLOTS = [
  ["plot-x", "ball x [mm]", [["mx", "#d62728", 1e3], ["ex", "#1f77b4", 1e3],
                             ["rx", "#2ca02c", 1e3]]],
  ["plot-y", "ball y [mm]", [["my", "#d62728", 1e3], ["ey", "#1f77b4", 1e3],
                             ["ry", "#2ca02c", 1e3]]],
  ["plot-angles", "plate angles [deg]", [["alpha", "#9467bd", 180 / Math.PI],
                                         ["beta", "#8c564b", 180 / Math.PI]]],
  ["plot-tick", LABELS.tick + " [ms]", [["tick", "#333333", 1e3]]],
];
PLOTS.forEach(function (spec) {  // no line for a channel the run does not have
  spec[2] = spec[2].filter(function (line) {
    var channel = CHANNEL[line[0]];
    return !channel || LABELS[channel] !== null;
  });
});
document.getElementById("legend").innerHTML = Object.keys(COLORS).filter(function (c) {
  return LABELS[c] !== null;
}).map(function (c) {
  var span = document.createElement("span");
  span.style.color = COLORS[c];
  span.textContent = "\u25cf " + LABELS[c];
  return span.outerHTML;
}).join("");
window.liveView = {packets: 0, last: null,
  node: function (path) {
    var node = viewer.scene_tree.find(path);
    return node.object ? Array.from(node.object.matrix.elements) : null;
  }};
var dirty = false;

function draw() {
  dirty = false;
  var t = series.t;
  var tEnd = t.length ? t[t.length - 1] : 0;
  PLOTS.forEach(function (spec) {
    var canvas = document.getElementById(spec[0]);
    var w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    var ctx = canvas.getContext("2d");
    ctx.clearRect(0, 0, w, h);
    var lo = Infinity, hi = -Infinity;
    spec[2].forEach(function (line) {
      series[line[0]].forEach(function (v) {
        if (v !== null) { lo = Math.min(lo, v * line[2]); hi = Math.max(hi, v * line[2]); }
      });
    });
    if (!isFinite(lo)) { lo = -1; hi = 1; }
    if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
    var pad = 0.08 * (hi - lo); lo -= pad; hi += pad;
    var left = 48, bottom = h - 14;
    ctx.strokeStyle = "#bbb"; ctx.strokeRect(left, 2, w - left - 2, bottom - 2);
    ctx.fillStyle = "#333";
    ctx.fillText(spec[1], left + 4, 12);
    ctx.fillText(hi.toPrecision(3), 2, 12);
    ctx.fillText(lo.toPrecision(3), 2, bottom);
    ctx.fillText("t = " + tEnd.toFixed(2) + " s", w - 80, h - 2);
    // the time axis spans the rows shown (a short run fills the plot), at most WINDOW
    var span = Math.min(WINDOW, Math.max(t.length ? tEnd - t[0] : 0, 0.5));
    var x = function (ti) { return left + (w - left - 2) * (1 - (tEnd - ti) / span); };
    var y = function (v) { return bottom - (bottom - 2) * (v - lo) / (hi - lo); };
    spec[2].forEach(function (line) {
      var values = series[line[0]];
      ctx.strokeStyle = line[1]; ctx.beginPath();
      var pen = false;
      for (var i = 0; i < t.length; i++) {
        if (values[i] === null) { pen = false; continue; }
        var px = x(t[i]), py = y(values[i] * line[2]);
        if (pen) { ctx.lineTo(px, py); } else { ctx.moveTo(px, py); pen = true; }
      }
      ctx.stroke();
    });
  });
}

function addRows(packet) {
  var rows = packet.rows, lastT = series.t.length ? series.t[series.t.length - 1] : -Infinity;
  var skip = 0;  // rows already shown (a new page makes the view resend its recent rows)
  while (skip < rows.t.length && rows.t[skip] !== null && rows.t[skip] <= lastT) { skip++; }
  Object.keys(series).forEach(function (key) {
    Array.prototype.push.apply(series[key], rows[key].slice(skip));
  });
  var t = series.t, drop = 0;
  while (drop < t.length && t[t.length - 1] - t[drop] > WINDOW) { drop++; }
  if (drop) { Object.keys(series).forEach(function (key) { series[key].splice(0, drop); }); }
  window.liveView.packets += 1;
  window.liveView.last = packet;
  document.getElementById("status").textContent = "tick " + packet.k + ", ball ("
    + (1e3 * packet.ball[0]).toFixed(1) + ", " + (1e3 * packet.ball[1]).toFixed(1) + ") mm";
  if (!dirty) { dirty = true; requestAnimationFrame(draw); }
}

var socket = new WebSocket("ws://" + location.host + "/ws");
socket.binaryType = "arraybuffer";
socket.onmessage = function (msg) {
  if (typeof msg.data === "string") { addRows(JSON.parse(msg.data)); }
  else { viewer.handle_command_bytearray(new Uint8Array(msg.data)); }
};
socket.onclose = function () { document.getElementById("status").textContent += " (ended)"; };
</script>
</body>
</html>
"""


def page_html(labels: dict[str, str | None] | None = None,
              title: str = "stewart live view") -> str:
    """The page's HTML.

    Args:
        labels: the names of the ``measurement``, ``estimate`` and ``reference`` lines
            (None: that line is not drawn) and ``tick``, the time plot's title; default a
            control loop's (:data:`LOOP_LABELS`).
        title: the page's title.
    """
    return (PAGE.replace("@WINDOW@", repr(WINDOW_SECONDS))
            .replace("@LABELS@", json.dumps({**LOOP_LABELS, **(labels or {})}))
            .replace("@TITLE@", html.escape(title)))

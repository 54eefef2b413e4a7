#!/usr/bin/env python3
"""The web viewer in a real browser: Debian's headless Chromium, driven by chromedriver
over the WebDriver protocol (plain HTTP, no client library), against a real
ratslam-server that a ratslam-client maps the simulated loop on.

From the browser's side it checks that the page logs no console error, that it draws as
many experiences as GetMapStats counts, that a robot's live pose moves while frames
stream, and that a click on an experience shows its landmark. It saves a screenshot and
the page's frame times to OUT_DIR, and prints "viewer works" at the end.

Usage: viewer_test.py RATSLAM_SERVER RATSLAM_CLIENT CONFIG OUT_DIR
       viewer_test.py RATSLAM_SERVER RATSLAM_CLIENT CONFIG OUT_DIR --big-map DB
The second form measures instead: the page's frame time on map "big" of DB (made by
`RATSLAM_BENCH_KEEP_DB=DB ratslam-bench --benchmark_filter=GetMapGraph`), whole and zoomed.
"""
import base64
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

server_bin, client_bin, config, out_dir = sys.argv[1:5]
big_map = sys.argv[6] if len(sys.argv) > 6 and sys.argv[5] == "--big-map" else None
os.makedirs(out_dir, exist_ok=True)
work = tempfile.mkdtemp(prefix="viewer_test_")
if big_map:
    shutil.copy(big_map, os.path.join(work, "maps.db"))
processes = []


def fail(message):
    print(f"FAILED: {message}")
    log = os.path.join(work, "server.log")
    if os.path.exists(log):
        print(open(log).read()[-4000:])
    for p in processes:
        p.kill()
    sys.exit(1)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(what, predicate, timeout=30.0, interval=0.2):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    fail(f"timed out waiting for {what}")


def http(method, url, body=None, token=None, host=None):
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data=data, method=method)
    request.add_header("Content-Type", "application/json")
    if host:
        request.add_header("Host", host)
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=60) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


# --- the server, with a read-write and a read-only token ---------------------------------
with open(os.path.join(work, "rw"), "w") as f:
    f.write("rw-token\n")
with open(os.path.join(work, "ro"), "w") as f:
    f.write("ro-token\n")
with open(os.path.join(work, "server.pbtxt"), "w") as f:
    f.write(f'access_token_file: "{work}/rw"\nread_only_token_file: "{work}/ro"\n')
log = open(os.path.join(work, "server.log"), "w")
server = subprocess.Popen([server_bin, "--config", f"{work}/server.pbtxt", "--listen", "127.0.0.1:0",
                           "--http-listen", "127.0.0.1:0", "--db", f"{work}/maps.db"], stdout=log, stderr=log)
processes.append(server)


def server_line(prefix):
    text = open(os.path.join(work, "server.log")).read()
    m = re.search("^" + prefix + " (\\S+)$", text, re.M)
    return m.group(1) if m else None


address = wait_for("the server's address", lambda: server_line("listening on"))
url = wait_for("the viewer's URL", lambda: server_line("viewer on"))
client = [client_bin, "--server", address, "--token-file", f"{work}/rw"]
if not big_map:
    subprocess.run(client + ["maps", "create", "loop", "--config", config], check=True, stdout=subprocess.DEVNULL)

# --- the API's own checks: tokens and bad input -----------------------------------------
status, _ = http("GET", url + "api/maps")
if status != 401:
    fail(f"no token: {status}, not 401")
status, _ = http("GET", url + "api/maps", token="wrong")
if status != 401:
    fail(f"a wrong token: {status}, not 401")
status, body = http("GET", url + "api/maps", token="ro-token")
if status != 200 or json.loads(body)["maps"][0]["name"] != ("big" if big_map else "loop"):
    fail(f"the read-only token: {status} {body[:200]}")
# Bytes gRPC cannot carry in metadata (a tab, a non-ASCII letter) once aborted the server.
for bad in ("ro-token\tx", "ro-t\u00e9ken"):
    status, _ = http("GET", url + "api/maps", token=bad)
    if status != 401:
        fail(f"a token with bytes no token has: {status}, not 401")
status, body = http("GET", url + "api/maps/loop/watch", token="wrong")
if status != 401:
    fail(f"a watch with a wrong token: {status}, not 401")
# DNS rebinding: a local viewer answers only requests addressed to a loopback name.
for host in ("attacker.example:8080", "127.0.0.1.attacker.example", "localhost.attacker.example", "127.1",
             "[::1]x.attacker.example"):
    status, body = http("GET", url + "api/maps", token="ro-token", host=host)
    if status != 403 or json.loads(body)["code"] != "PERMISSION_DENIED":
        fail(f"a request for host {host}: {status} {body[:200]}")
for host in ("localhost", "127.0.0.1:1", "[::1]:80", "LOCALHOST"):
    status, body = http("GET", url + "api/maps", token="ro-token", host=host)
    if status != 200:
        fail(f"a request for host {host}: {status} {body[:200]}")
status, body = http("GET", url + "api/maps/nope/watch", token="ro-token")
if status != 404:
    fail(f"a watch of an unknown map: {status}, not 404")
status, body = http("GET", url + "api/maps/nope/stats", token="ro-token")
if status != 404 or json.loads(body)["code"] != "NOT_FOUND":
    fail(f"an unknown map: {status} {body[:200]}")
status, body = http("GET", url + "api/maps/loop/graph?page_token=garbage", token="ro-token")
def violated_fields(body):
    """The fields a JSON error's google.rpc.BadRequest detail names."""
    return [v["field"] for d in json.loads(body).get("details", [])
            if d.get("@type") == "type.googleapis.com/google.rpc.BadRequest" for v in d["fieldViolations"]]
if status != 400 or "page_token" not in json.loads(body)["message"] or violated_fields(body) != ["page_token"]:
    fail(f"a bad page token: {status} {body[:300]}")
status, body = http("GET", url + "api/maps/loop/graph?page_size=many", token="ro-token")
if status != 400 or violated_fields(body) != ["page_size"]:
    fail(f"a page size that is no number: {status} {body[:300]}")

# --- the browser ------------------------------------------------------------------------
driver_port = free_port()
driver = subprocess.Popen(["chromedriver", f"--port={driver_port}"], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL)
processes.append(driver)
wd = f"http://127.0.0.1:{driver_port}"


def driver_up():
    try:
        return http("GET", wd + "/status")[0] == 200
    except OSError:
        return False


wait_for("chromedriver", driver_up)
capabilities = {"capabilities": {"alwaysMatch": {
    "browserName": "chrome",
    "goog:chromeOptions": {
        "binary": shutil.which("chromium") or "/usr/bin/chromium",
        # CI runs as root, where Chromium's sandbox cannot start.
        "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--window-size=1280,800", f"--user-data-dir={work}/chromium"],
    },
    "goog:loggingPrefs": {"browser": "ALL"},
}}}
status, body = http("POST", wd + "/session", capabilities)
if status != 200:
    fail(f"no browser session: {status} {body[:500]}")
session = json.loads(body)["value"]["sessionId"]
s = f"{wd}/session/{session}"


def js(script, *args):
    status, body = http("POST", s + "/execute/sync", {"script": script, "args": list(args)})
    if status != 200:
        fail(f"script failed: {script[:80]}: {body[:300]}")
    return json.loads(body)["value"]


def console_errors():
    status, body = http("POST", s + "/se/log", {"type": "browser"})
    if status != 200:
        return []
    return [e for e in json.loads(body)["value"] if e.get("level") == "SEVERE"]


def measure_big_map():
    http("POST", s + "/url", {"url": url + "?map=big#token=ro-token"})
    status, body = http("GET", url + "api/maps/big/stats", token="ro-token")
    n = int(json.loads(body)["experiences"])
    start = time.time()
    wait_for(f"the page to draw {n} experiences", lambda: js("return window.ratslamViewer.drawnExperiences") == n,
             timeout=120, interval=0.05)
    loaded = time.time() - start
    results = {"experiences": n, "seconds_to_first_full_draw": round(loaded, 2)}
    for name, zoom in (("whole map", None), ("zoomed in 20x", 20)):
        if zoom:
            js("window.ratslamViewer.redraw(arguments[0])", zoom)
        times = []
        for _ in range(30):
            status, body = http("POST", s + "/execute/async", {"script": """
              const done = arguments[arguments.length - 1], v = window.ratslamViewer;
              const before = v.frameTimes.length; v.redraw();
              const t0 = performance.now();
              requestAnimationFrame(() => requestAnimationFrame(() =>
                done({draw: v.frameTimes[v.frameTimes.length - 1], frame: performance.now() - t0})));""",
                                                             "args": []})
            times.append(json.loads(body)["value"])
        draws = sorted(t["draw"] for t in times)
        results[name] = {"draw_ms_median": round(draws[len(draws) // 2], 1), "draw_ms_max": round(draws[-1], 1),
                         "drawn_links": js("return window.ratslamViewer.drawnLinks")}
    status, body = http("GET", s + "/screenshot")
    with open(os.path.join(out_dir, "viewer_big.png"), "wb") as f:
        f.write(base64.b64decode(json.loads(body)["value"]))
    print(json.dumps(results, indent=1))
    http("DELETE", s)
    for p in processes:
        p.terminate()
    sys.exit(0)


if big_map:
    measure_big_map()

# The read-only token, as a user would pass it (the page moves it out of the address bar).
http("POST", s + "/url", {"url": url + "?map=loop#token=ro-token"})
wait_for("the page to open the map", lambda: js("return window.ratslamViewer && window.ratslamViewer.map") == "loop")
if "token" in js("return location.href"):
    fail("the token stayed in the address bar")

# --- a robot streams in (nearly) real time; its pose moves on the page --------------------
stream = subprocess.Popen(client + ["stream", "--map", "loop", "--quiet", "--client", "robot-1", "--realtime", "15"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
processes.append(stream)
pose_js = "const s = [...window.ratslamViewer.sessions.values()].find(r => r.pose); return s ? s.pose : null;"
first = wait_for("a live pose on the page", lambda: js(pose_js), timeout=30)
time.sleep(1.5)
second = js(pose_js)
if second is None or abs(second["x"] - first["x"]) + abs(second["y"] - first["y"]) < 1e-6:
    fail(f"the live pose did not move while frames streamed: {first} then {second}")
output, _ = stream.communicate(timeout=120)
if stream.returncode != 0:
    fail(f"the stream failed: {output.decode()[-1000:]}")

# --- every experience drawn ---------------------------------------------------------------
status, body = http("GET", url + "api/maps/loop/stats", token="ro-token")
experiences = int(json.loads(body)["experiences"])
wait_for(f"the page to draw {experiences} experiences",
         lambda: js("return window.ratslamViewer.drawnExperiences") == experiences, timeout=30)

# --- a click on an experience shows its landmark --------------------------------------------
target = js("""
  const v = window.ratslamViewer, r = v.canvasRect();
  for (let i = 0; i < v.experiences; ++i) {
    const p = v.screenOf(i);
    if (p.x > 20 && p.y > 20 && p.x < innerWidth - 340 && p.y < innerHeight - 20)
      return {id: i, x: Math.round(r.left + p.x), y: Math.round(r.top + p.y)};
  }
  return null;""")
if target is None:
    fail("no experience on screen to click")
actions = {"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": [
    {"type": "pointerMove", "duration": 0, "x": target["x"], "y": target["y"], "origin": "viewport"},
    {"type": "pointerDown", "button": 0},
    {"type": "pointerUp", "button": 0}]}]}
status, body = http("POST", s + "/actions", actions)
if status != 200:
    fail(f"the click failed: {body[:300]}")
wait_for("the landmark's picture", lambda: js(
    "const i = document.getElementById('landmark-image');"
    "return !document.getElementById('landmark').hidden && i.complete && i.naturalWidth > 0;"))
title = js("return document.getElementById('landmark-title').textContent")
if "Landmark" not in title:
    fail(f"the landmark panel says {title!r}")

# --- what the page logged, what it looked like, how fast it drew ---------------------------
errors = console_errors()
if errors:
    fail(f"the page logged errors: {errors}")
status, body = http("GET", s + "/screenshot")
with open(os.path.join(out_dir, "viewer.png"), "wb") as f:
    f.write(base64.b64decode(json.loads(body)["value"]))
frame_times = js("return window.ratslamViewer.frameTimes")
with open(os.path.join(out_dir, "viewer_frame_times.json"), "w") as f:
    json.dump(frame_times, f)
http("DELETE", s)
for p in processes:
    if p.poll() is None:
        p.terminate()
server.wait(timeout=30)
if server.returncode != 0:
    fail(f"the server exited {server.returncode}")
print(f"{experiences} experiences drawn, landmark shown ({title}), {len(frame_times)} frames "
      f"(longest {max(frame_times):.1f} ms)")
print("viewer works")

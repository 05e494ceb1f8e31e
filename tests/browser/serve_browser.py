#!/usr/bin/env python3
"""`kitti-prep serve` in a real browser: headless Chromium driven over the
DevTools protocol (its `--remote-debugging-pipe`: JSON messages on file
descriptors 3 and 4, so only the standard library is needed).

    python3 tests/browser/serve_browser.py --bin target/release/kitti-prep \
        --shared ../shared/kitti [--screenshots docs/img/serve] [--timings FILE]

Checks, on the shared val split with the shared detections:
- the table loads, counting every label and detection;
- a filter typed into the page gives the count the same filter gives over
  `kitti-prep eval --matches`' rows;
- the frame view's picture is `kitti-prep show`'s PNG for that frame and
  options, byte for byte;
- the URL round trip: a view's URL opened afresh restores its filters,
  sort and page; keyboard navigation moves through the filtered set.
Exits 1 on the first failed check. The server listens on 127.0.0.1 with a
free port and stops itself (bounded requests and seconds).
"""

import argparse
import base64
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

PRED = "pointgnn_car_val"


class Browser:
    """Headless Chromium on a DevTools pipe, one page attached."""

    def __init__(self, binary, width=1400, height=900):
        self.profile = tempfile.mkdtemp(prefix="kp-chromium-")
        to_chrome_r, self._to_chrome_w = os.pipe()
        self._from_chrome_r, from_chrome_w = os.pipe()

        def wire():
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        self.proc = subprocess.Popen(
            [
                binary,
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--hide-scrollbars",
                "--remote-debugging-pipe",
                f"--user-data-dir={self.profile}",
                "about:blank",
            ],
            preexec_fn=wire,
            close_fds=False,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buf = b""
        self._id = 0
        self.session = None
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call(
            "Target.attachToTarget", {"targetId": target, "flatten": True}
        )["sessionId"]
        self.call("Page.enable")
        self.call("Runtime.enable")
        self.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
        )

    def _read_message(self, deadline):
        while b"\0" not in self._buf:
            if time.time() > deadline:
                raise TimeoutError("no answer from Chromium")
            chunk = os.read(self._from_chrome_r, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, params=None, timeout=60):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if self.session:
            msg["sessionId"] = self.session
        os.write(self._to_chrome_w, json.dumps(msg).encode() + b"\0")
        deadline = time.time() + timeout
        while True:
            m = self._read_message(deadline)
            if m.get("id") == self._id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m["result"]

    def eval(self, expr, timeout=60):
        r = self.call(
            "Runtime.evaluate",
            {"expression": expr, "awaitPromise": True, "returnByValue": True},
            timeout,
        )
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def goto(self, url, state, timeout=30):
        self.call("Page.navigate", {"url": url})
        return self.wait(f"document.body && document.body.dataset.state === '{state}'", timeout)

    def wait(self, cond, timeout=30):
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                if self.eval(f"!!({cond})"):
                    return
            except RuntimeError:
                pass
            time.sleep(0.05)
        raise TimeoutError(f"waited {timeout} s for {cond}")

    def key(self, key, code, vk):
        for t in ("keyDown", "keyUp"):
            self.call(
                "Input.dispatchKeyEvent",
                {"type": t, "key": key, "code": code, "windowsVirtualKeyCode": vk},
            )

    def screenshot(self, path, scale=0.6, element=None):
        """The page's top (at most 1400 px), or one element's box."""
        if element:
            x, y, w, h = self.eval(
                f"(() => {{ const r = document.getElementById('{element}').getBoundingClientRect();"
                " return [r.x, r.y + window.scrollY, r.width, Math.min(r.height, 1400)]; })()"
            )
        else:
            x, y = 0, 0
            w, h = self.eval(
                "[document.documentElement.scrollWidth, Math.min(document.documentElement.scrollHeight, 1400)]"
            )
        r = self.call(
            "Page.captureScreenshot",
            {
                "format": "png",
                "captureBeyondViewport": True,
                "clip": {"x": x, "y": y, "width": w, "height": h, "scale": scale},
            },
        )
        with open(path, "wb") as f:
            f.write(base64.b64decode(r["data"]))

    def close(self):
        try:
            self.call("Browser.close", timeout=5)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.profile, ignore_errors=True)


def check(cond, what):
    if not cond:
        print(f"FAIL: {what}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {what}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True, help="the kitti-prep binary")
    ap.add_argument("--shared", required=True, help="the shared KITTI root")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "chromium")
    ap.add_argument("--split", default="val")
    ap.add_argument("--screenshots", help="write one PNG per page into this folder")
    ap.add_argument("--timings", help="append the measured times (JSON) to this file")
    args = ap.parse_args()
    root = os.path.abspath(args.shared)
    pred = os.path.join(root, "predictions", PRED)
    sizes = os.path.join(root, "image_sizes_derived.tsv")
    work = tempfile.mkdtemp(prefix="kp-serve-browser-")
    timings = {}

    # eval --matches over the split: the reference for the filter's count.
    matches = os.path.join(work, "matches.csv")
    subprocess.run(
        [args.bin, "eval", "--gt", os.path.join(root, "training/label_2"), "--pred", pred,
         "--split", args.split, "--matches", matches],
        check=True, stdout=subprocess.DEVNULL,
    )
    with open(matches, newline="") as f:
        rows = list(csv.DictReader(f))
    want_fp = sum(
        1 for r in rows
        if r["metric"] == "2d" and r["role"] == "det" and r["class"] == "Car"
        and r["status"] == "fp" and float(r["score"]) >= 0.5
    )
    want_fn_far = sum(
        1 for r in rows
        if r["metric"] == "3d" and r["role"] == "gt" and r["class"] == "Car"
        and r["status"] == "fn" and float(r["gt_z"]) >= 40
    )

    server = subprocess.Popen(
        [args.bin, "serve", root, "--split", args.split, "--pred", pred,
         "--image-sizes", sizes, "--port", "0", "--max-requests", "5000", "--stop-after", "600"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    browser = None
    try:
        line = server.stdout.readline()
        check("http://127.0.0.1:" in line, f"the server prints its address: {line.strip()}")
        base = line.split("http://")[1].split("/")[0]
        base = f"http://{base}"
        browser = Browser(args.chromium)

        # 1. The table loads: every label and detection counted.
        browser.goto(base + "/", "table")
        meta = browser.eval("fetch('/api/meta').then(r => r.json())")
        total = int(browser.eval("document.getElementById('count').textContent"))
        check(total == meta["rows"] and total > 10000,
              f"the table counts every row of split {args.split}: {total}")
        n_rows = browser.eval("document.querySelectorAll('#objects tbody tr').length")
        check(n_rows == 100, f"the first page shows 100 rows ({n_rows})")
        timings["first_paint_ms"] = browser.eval("Number(document.body.dataset.paintedAt)")
        if args.screenshots:
            os.makedirs(args.screenshots, exist_ok=True)
            browser.screenshot(os.path.join(args.screenshots, "table.png"), scale=0.5)

        # 2. A filter typed into the page: the count of eval --matches.
        fill = """(async () => {
            const set = (id, v) => { const e = document.getElementById(id); e.value = v;
                e.dispatchEvent(new Event('input', {bubbles: true})); };
            document.body.dataset.state = 'typing';
            set('f-source', '%s'); set('f-class', 'Car'); set('f-status', 'fp'); set('f-score', '0.5-inf');
            return true; })()""" % PRED
        browser.eval(fill)
        browser.wait("document.body.dataset.state === 'table'")
        got = int(browser.eval("document.getElementById('count').textContent"))
        check(got == want_fp, f"source={PRED} class=Car status=fp score>=0.5: page {got}, eval --matches {want_fp}")
        timings["filter_ms"] = browser.eval("Number(document.body.dataset.painted)")
        check("score=0.5-inf" in browser.eval("location.search"), "the filter is kept in the URL")

        # 3. The URL round trip: a shared link restores the view.
        url = (base + "/?source=gt&vs=%s&class=Car&metric=3d&status=fn&depth=40-inf&sort=-depth&page=1&size=50" % PRED)
        browser.goto(url, "table")
        got = int(browser.eval("document.getElementById('count').textContent"))
        check(got == want_fn_far, f"far missed cars (3d) by URL: page {got}, eval --matches {want_fn_far}")
        vals = browser.eval("['f-class','f-depth','f-sort','f-metric','f-status','f-size'].map(i => document.getElementById(i).value)")
        check(vals == ["Car", "40-inf", "-depth", "3d", "fn", "50"], f"the inputs restored from the URL: {vals}")
        pager = browser.eval("document.getElementById('pager').textContent")
        check("page 2 of" in pager, f"the page restored: {pager}")
        depths = browser.eval("[...document.querySelectorAll('#objects tbody tr')].map(tr => Number(tr.children[5].textContent))")
        check(depths == sorted(depths, reverse=True) and all(d >= 40 for d in depths) and depths,
              "sorted by depth, descending, all beyond 40 m")
        # Change the sort in the page, then open its URL afresh.
        browser.eval("document.body.dataset.state = 'x'; document.querySelectorAll('#objects th')[5].click(); true")
        browser.wait("document.body.dataset.state === 'table'")
        shared = browser.eval("location.href")
        first = browser.eval("document.querySelector('#objects tbody tr').dataset.id")
        browser.goto(base + "/summary", "summary")
        browser.goto(shared, "table")
        check(browser.eval("document.getElementById('f-sort').value") == "depth"
              and browser.eval("document.querySelector('#objects tbody tr').dataset.id") == first,
              f"a URL copied from the page restores the same view: {shared}")

        # 4. The frame view: show's picture, previous / next by keyboard.
        out = os.path.join(work, "show")
        subprocess.run(
            [args.bin, "show", root, "000001", "--pred", pred, "--bev", "--image-sizes", sizes, "--out", out],
            check=True, stdout=subprocess.DEVNULL,
        )
        with open(os.path.join(out, "000001.png"), "rb") as f:
            want_png = f.read()
        browser.goto(base + f"/frame/000001?source={PRED}&class=Car&sort=-score&at=0&bev=1", "frame")
        browser.wait(f"document.getElementById('img-{PRED}').complete && document.getElementById('img-{PRED}').naturalWidth > 0")
        # The picture's own request, as the page made it (Resource Timing:
        # request start to the last byte), not this script's polling.
        timings["frame_png_ms"] = browser.eval(
            f"(e => e.responseEnd - e.requestStart)(performance.getEntriesByName(document.getElementById('img-{PRED}').src)[0])")
        got_png = browser.eval(f"""fetch(document.getElementById('img-{PRED}').src).then(r => r.arrayBuffer()).then(b => {{
            let s = ''; const u = new Uint8Array(b); for (let i = 0; i < u.length; i++) s += String.fromCharCode(u[i]); return btoa(s); }})""")
        check(base64.b64decode(got_png) == want_png, "the frame view's picture is show --pred --bev's PNG, byte for byte")
        nat = browser.eval(f"[document.getElementById('img-{PRED}').naturalWidth, document.getElementById('img-gt').naturalWidth]")
        check(nat[0] == nat[1] and nat[0] > 1000, f"ground truth and detections drawn side by side: {nat}")
        # The first object of the filter, selected and outlined.
        first = browser.eval(f"fetch('/api/nav?source={PRED}&class=Car&sort=-score&at=0').then(r => r.json())")
        browser.goto(base + f"/frame/{first['row']['frame']}?source={PRED}&class=Car&sort=-score&at=0&bev=1", "frame")
        browser.wait(f"document.getElementById('img-{PRED}').complete && document.getElementById('img-{PRED}').naturalWidth > 0")
        browser.wait("!!document.getElementById('highlight')", 10)
        sel = browser.eval("document.querySelector('#frame-objects tr.selected') !== null")
        check(sel, f"the selected object ({first['row']['source']} line {first['row']['line']}) is highlighted and marked in the list")
        if args.screenshots:
            browser.screenshot(os.path.join(args.screenshots, "frame.png"), scale=0.5)
        nav = browser.eval(f"fetch('/api/nav?source={PRED}&class=Car&sort=-score&at=1').then(r => r.json())")
        browser.eval("document.body.dataset.state = 'x'; true")
        browser.key("ArrowRight", "ArrowRight", 39)
        browser.wait("document.body.dataset.state === 'frame'")
        here = browser.eval("location.pathname + location.search")
        check(here.startswith(f"/frame/{nav['row']['frame']}?") and "at=1" in here,
              f"ArrowRight moves to the next object of the filter: {here}")
        browser.goto(base + "/frame/000006?at=0&source=gt", "frame")
        browser.wait("document.getElementById('img-gt').complete && document.getElementById('img-gt').naturalWidth > 0")
        # From the navigation's start to the picture's last byte, in the
        # page's own clock (the script's polling is not counted).
        timings["frame_view_ms"] = browser.eval(
            "performance.getEntriesByName(document.getElementById('img-gt').src)[0].responseEnd")
        with open(sizes) as f:
            table = [l.split("\t") for l in f if l.startswith("000006\t")]
        want_w = int(table[0][4])
        check(browser.eval("document.getElementById('img-gt').naturalWidth") == want_w,
              f"a frame without an image gets a blank canvas of its size ({want_w} px wide)")

        # 5. The summary and problems pages.
        browser.goto(base + "/summary", "summary")
        links = browser.eval("document.querySelectorAll('#app a[href^=\"/?\"]').length")
        check(links > 20, f"the summary links its figures to the objects behind them ({links} links)")
        href = browser.eval("document.querySelector('#stats-class_difficulty a').getAttribute('href')")
        cell = int(browser.eval("document.querySelector('#stats-class_difficulty a').textContent"))
        browser.goto(base + href, "table")
        got = int(browser.eval("document.getElementById('count').textContent"))
        check(got == cell, f"a stats cell's link gives its objects: {href}: {got} = {cell}")
        if args.screenshots:
            browser.goto(base + "/summary", "summary")
            browser.wait("[...document.querySelectorAll('.curves img')].slice(0, 3).every(i => i.complete)")
            browser.screenshot(os.path.join(args.screenshots, "summary.png"), scale=0.5)
            browser.wait("[...document.querySelectorAll('.curves img')].every(i => i.complete)", 60)
            browser.screenshot(os.path.join(args.screenshots, "summary_eval.png"), scale=0.5, element=f"eval-{PRED}")
            browser.goto(base + "/problems", "problems")
            browser.screenshot(os.path.join(args.screenshots, "problems.png"))
    finally:
        if browser:
            browser.close()
        server.terminate()
        try:
            code = server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            code = None
        shutil.rmtree(work, ignore_errors=True)
    check(code == 0, f"the server exits 0 on SIGTERM ({code})")
    print("timings: " + json.dumps(timings))
    if args.timings:
        with open(args.timings, "a") as f:
            f.write(json.dumps(timings) + "\n")


if __name__ == "__main__":
    main()

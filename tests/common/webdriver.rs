//! A WebDriver client for Debian's `chromedriver` and headless `chromium`, over the plain HTTP
//! client of [`super::http`]: enough to load a page, run script in it, move the mouse and take
//! screenshots.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use super::http::exchange_open as exchange;

/// A browser session; the driver and the browser end when it is dropped.
pub struct Browser {
    driver: Child,
    addr: String,
    session: String,
}

fn call(addr: &str, method: &str, path: &str, body: Option<&Value>) -> Value {
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let raw = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nConnection: close\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    let r = exchange(addr, raw.as_bytes())
        .unwrap_or_else(|| panic!("chromedriver: no answer to {path}"));
    let v: Value = serde_json::from_slice(&r.body).unwrap_or(Value::Null);
    assert_eq!(r.status, 200, "chromedriver {method} {path}: {v}");
    v["value"].clone()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The driver program: `$WAVEDB_CHROMEDRIVER` or Debian's.
pub fn driver_path() -> String {
    std::env::var("WAVEDB_CHROMEDRIVER").unwrap_or_else(|_| "/usr/bin/chromedriver".into())
}

impl Browser {
    /// Starts chromedriver and a headless Chromium of `width` × `height` pixels, with WebGL on
    /// its software renderer.
    pub fn start(width: u32, height: u32) -> Browser {
        let port = free_port();
        let driver = Command::new(driver_path())
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| {
                panic!(
                    "cannot start {} ({e}): apt-get install chromium-driver",
                    driver_path()
                )
            });
        let addr = format!("127.0.0.1:{port}");
        let start = Instant::now();
        while std::net::TcpStream::connect(&addr).is_err() {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "chromedriver did not start"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let profile = tempfile::tempdir().unwrap().keep();
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:loggingPrefs": {"browser": "ALL"},
            "goog:chromeOptions": {
                "binary": std::env::var("WAVEDB_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into()),
                "args": [
                    "--headless=new", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                    "--use-angle=swiftshader", "--disable-quic", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    "--disable-dev-shm-usage", format!("--window-size={width},{height}"),
                    format!("--user-data-dir={}", profile.display()),
                ]
            }
        }}});
        let v = call(&addr, "POST", "/session", Some(&caps));
        let session = v["sessionId"].as_str().expect("a session id").to_string();
        Browser {
            driver,
            addr,
            session,
        }
    }

    fn at(&self, path: &str) -> String {
        format!("/session/{}{path}", self.session)
    }

    /// Loads `url`.
    pub fn open(&self, url: &str) {
        call(
            &self.addr,
            "POST",
            &self.at("/url"),
            Some(&json!({"url": url})),
        );
    }

    /// Runs `script` (a function body; `arguments` holds `args`) and returns its value.
    pub fn eval(&self, script: &str, args: Value) -> Value {
        call(
            &self.addr,
            "POST",
            &self.at("/execute/sync"),
            Some(&json!({"script": script, "args": args})),
        )
    }

    /// Waits until `script` returns something truthy; returns it.
    pub fn wait_for(&self, script: &str, what: &str, limit: Duration) -> Value {
        let start = Instant::now();
        loop {
            let v = self.eval(script, json!([]));
            if !(v.is_null() || v == json!(false) || v == json!(0)) {
                return v;
            }
            assert!(start.elapsed() < limit, "waited {limit:?} for {what}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A mouse drag from `from` to `to` (viewport pixels) in `steps` moves.
    pub fn drag(&self, from: (f64, f64), to: (f64, f64), steps: usize) {
        let mut acts = vec![
            json!({"type": "pointerMove", "duration": 0, "x": from.0.round() as i64, "y": from.1.round() as i64, "origin": "viewport"}),
            json!({"type": "pointerDown", "button": 0}),
        ];
        for k in 1..=steps {
            let t = k as f64 / steps as f64;
            let (x, y) = (from.0 + t * (to.0 - from.0), from.1 + t * (to.1 - from.1));
            acts.push(json!({"type": "pointerMove", "duration": 16, "x": x.round() as i64, "y": y.round() as i64, "origin": "viewport"}));
        }
        acts.push(json!({"type": "pointerUp", "button": 0}));
        let body = json!({"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": acts}]});
        call(&self.addr, "POST", &self.at("/actions"), Some(&body));
    }

    /// Sets the range input `css` to `value` as a user's move of it would: the value, then an
    /// `input` event.
    pub fn set_range(&self, css: &str, value: usize) {
        self.eval(
            "const s = document.querySelector(arguments[0]); s.value = arguments[1]; s.dispatchEvent(new Event('input', {bubbles: true}));",
            json!([css, value]),
        );
    }

    /// Clicks the element `css`.
    pub fn click(&self, css: &str) {
        let el = call(
            &self.addr,
            "POST",
            &self.at("/element"),
            Some(&json!({"using": "css selector", "value": css})),
        );
        let id = el
            .as_object()
            .and_then(|o| o.values().next())
            .and_then(Value::as_str)
            .expect("an element id")
            .to_string();
        call(
            &self.addr,
            "POST",
            &self.at(&format!("/element/{id}/click")),
            Some(&json!({})),
        );
    }

    /// What the page wrote to the console and the browser logged for it (failed loads among
    /// them) since the last call: `(level, message)`.
    pub fn console(&self) -> Vec<(String, String)> {
        let v = call(
            &self.addr,
            "POST",
            &self.at("/se/log"),
            Some(&json!({"type": "browser"})),
        );
        v.as_array()
            .map(|a| {
                a.iter()
                    .map(|e| {
                        let text = |k: &str| e[k].as_str().unwrap_or("").to_string();
                        (text("level"), text("message"))
                    })
                    .collect()
            })
            .unwrap_or_default()
    }

    /// A Chrome DevTools Protocol command through the driver.
    pub fn cdp(&self, cmd: &str, params: Value) -> Value {
        call(
            &self.addr,
            "POST",
            &self.at("/goog/cdp/execute"),
            Some(&json!({"cmd": cmd, "params": params})),
        )
    }

    /// Makes the viewport as tall as the document, so that everything on the page is laid out
    /// in view (lazy images load) and [`Browser::screenshot`] shows the whole page.
    pub fn fit_viewport_to_page(&self, width: u32) {
        let height = self.eval(
            "return Math.ceil(document.documentElement.scrollHeight)",
            json!([]),
        );
        self.cdp(
            "Emulation.setDeviceMetricsOverride",
            json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}),
        );
    }

    /// A screenshot of the viewport, as PNG bytes.
    pub fn screenshot(&self) -> Vec<u8> {
        let v = call(&self.addr, "GET", &self.at("/screenshot"), None);
        base64_decode(v.as_str().expect("base64 text"))
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = exchange(
            &self.addr,
            format!(
                "DELETE /session/{} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Length: 0\r\n\r\n",
                self.session, self.addr
            )
            .as_bytes(),
        );
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// Standard base64 (RFC 4648) without line breaks, padding optional.
pub fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s
        .bytes()
        .filter(|&c| c != b'=' && !c.is_ascii_whitespace())
        .collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| val(c) as u32).collect();
        let n = v.iter().fold(0u32, |a, &x| (a << 6) | x) << (6 * (4 - v.len()));
        out.extend_from_slice(&n.to_be_bytes()[1..v.len()]);
    }
    out
}

/// The RGBA pixels of a PNG and its width.
pub fn pixels(png: &[u8]) -> (Vec<u8>, usize) {
    let mut dec = png::Decoder::new(std::io::Cursor::new(png));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::ALPHA);
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (buf, info.width as usize)
}

/// How many pixels differ between two screenshots inside `rect` (x, y, w, h in pixels).
pub fn changed_pixels(a: &[u8], b: &[u8], rect: (usize, usize, usize, usize)) -> usize {
    let (pa, w) = pixels(a);
    let (pb, _) = pixels(b);
    let (x0, y0, rw, rh) = rect;
    let mut n = 0;
    for y in y0..y0 + rh {
        for x in x0..x0 + rw {
            let i = 4 * (y * w + x);
            if i + 4 <= pa.len() && i + 4 <= pb.len() && pa[i..i + 3] != pb[i..i + 3] {
                n += 1;
            }
        }
    }
    n
}

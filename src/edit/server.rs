//! The editor's HTTP server (interface in docs/editor.md) on [`super::http`]: each request checked for its `Host`, `Origin` and token before anything else,
//! and answered by the [`Session`].
//!
//! The checks follow the Jupyter server's: a token only the user's terminal has seen, and a
//! `Host` (and `Origin`, when sent) naming this server, so neither another local user nor a
//! web page open in the same browser (by a cross-site request or DNS rebinding) can drive it.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use super::http::{Listener, Refused, Request, Response};
use super::{EditError, Session};
use crate::mesh::MeshFormat;

/// The largest request body accepted.
pub const MAX_BODY: usize = 1 << 20;

/// A bound server, not yet serving.
pub struct Server {
    http: Listener,
    session: Arc<Session>,
    token: String,
    addr: SocketAddr,
    hosts: Vec<String>,
    meshing: Gate,
}

/// Frames meshed at once by `/api/mesh`.
const MESHING_AT_ONCE: usize = 2;

/// At most `n` holders at once; the others wait their turn.
struct Gate {
    free: std::sync::Mutex<usize>,
    freed: std::sync::Condvar,
}

/// A place in a [`Gate`], given back when dropped.
struct Pass<'a>(&'a Gate);

impl Gate {
    fn new(n: usize) -> Gate {
        Gate {
            free: std::sync::Mutex::new(n.max(1)),
            freed: std::sync::Condvar::new(),
        }
    }

    fn enter(&self) -> Pass<'_> {
        let mut free = self.free.lock().unwrap_or_else(|e| e.into_inner());
        while *free == 0 {
            free = self.freed.wait(free).unwrap_or_else(|e| e.into_inner());
        }
        *free -= 1;
        Pass(self)
    }
}

impl Drop for Pass<'_> {
    fn drop(&mut self) {
        *self.0.free.lock().unwrap_or_else(|e| e.into_inner()) += 1;
        self.0.freed.notify_one();
    }
}

/// `n` random bytes as hex, from the operating system's generator.
fn random_hex(n: usize) -> String {
    let mut b = vec![0u8; n];
    getrandom::fill(&mut b).expect("the operating system's random generator works");
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Equal strings, in time that does not depend on where they differ.
fn same_secret(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        match b[i] {
            b'%' if i + 2 < b.len() => match (hex(b[i + 1]), hex(b[i + 2])) {
                (Some(h), Some(l)) => {
                    out.push((h * 16 + l) as u8);
                    i += 3;
                    continue;
                }
                _ => out.push(b'%'),
            },
            b'+' => out.push(b' '),
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The query's pairs, decoded.
fn query_pairs(q: &str) -> Vec<(String, String)> {
    q.split('&')
        .filter(|p| !p.is_empty())
        .map(|p| {
            let (k, v) = p.split_once('=').unwrap_or((p, ""));
            (percent_decode(k), percent_decode(v))
        })
        .collect()
}

struct Answer {
    status: u16,
    body: Vec<u8>,
    content_type: &'static str,
    headers: Vec<(String, String)>,
}

impl Answer {
    fn json(status: u16, v: &serde_json::Value) -> Answer {
        Answer {
            status,
            body: serde_json::to_vec(v).expect("json"),
            content_type: "application/json",
            headers: Vec::new(),
        }
    }
    fn error(e: EditError) -> Answer {
        let a = Answer::json(e.status, &serde_json::json!({"error": e.message}));
        match e.allow {
            Some(m) => a.with("Allow", m),
            None => a,
        }
    }
    fn with(mut self, k: &str, v: impl Into<String>) -> Answer {
        self.headers.push((k.to_string(), v.into()));
        self
    }
}

fn millis(t: Instant) -> String {
    format!("{:.2}", t.elapsed().as_secs_f64() * 1e3)
}

impl Server {
    /// Binds `addr` (port 0: a free one), before anything is computed, so an address in use
    /// is refused at once.
    pub fn listen(addr: SocketAddr) -> Result<Listener, String> {
        Listener::bind(addr).map_err(|e| {
            format!("cannot listen on {addr}: {e}; choose another --port (0 picks a free one)")
        })
    }

    /// The server of `session` on `http`, with a new token.
    pub fn new(session: Arc<Session>, http: Listener) -> Server {
        let addr = http.addr();
        let port = addr.port();
        let mut hosts = vec![
            format!("127.0.0.1:{port}"),
            format!("localhost:{port}"),
            format!("[::1]:{port}"),
        ];
        if !addr.ip().is_unspecified() && !hosts.contains(&addr.to_string()) {
            hosts.push(addr.to_string());
        }
        Server {
            http,
            session,
            token: random_hex(24),
            addr,
            hosts,
            // Meshing a frame uses every core already, so a second frame at once only keeps
            // the cores busy while the first is encoded and sent; more would only add their
            // memory (a frame of thousands of slices is hundreds of MB).
            meshing: Gate::new(MESHING_AT_ONCE),
        }
    }

    /// The page's address, token included.
    pub fn url(&self) -> String {
        page_url(self.addr, &self.token)
    }

    /// The address bound.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Serves until `stop` is set; requests in progress finish first.
    pub fn serve(&self, stop: &AtomicBool) {
        self.http.serve(
            stop,
            MAX_BODY,
            |req| self.handle(req),
            |Refused(status, message)| finish(Answer::error(EditError::new(status, message))),
        );
    }

    fn handle(&self, req: &Request) -> Response {
        let start = Instant::now();
        let answer = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.answer(req)))
            .unwrap_or_else(|_| {
                Answer::error(EditError::new(
                    500,
                    "internal: the request's handler failed",
                ))
            });
        tracing::info!(
            method = %req.method,
            path = %req.target.split('?').next().unwrap_or(""),
            status = answer.status,
            ms = %millis(start),
            "request"
        );
        finish(answer)
    }

    /// Refuses a request whose `Host` or `Origin` is not this server, or without the token.
    fn check(&self, req: &Request, query: &[(String, String)]) -> Result<(), EditError> {
        let get = |name: &str| req.header(name).map(str::to_string);
        let forbidden = |m: String| EditError::new(403, m);
        match get("Host") {
            Some(h) if self.hosts.iter().any(|a| a.eq_ignore_ascii_case(&h)) => {}
            Some(h) => {
                return Err(forbidden(format!(
                    "Host `{h}` is not this server ({}): open the address `wavedb edit` printed",
                    self.hosts[0]
                )));
            }
            None => return Err(forbidden("the request has no Host header".into())),
        }
        if let Some(o) = get("Origin")
            && !self
                .hosts
                .iter()
                .any(|a| o.eq_ignore_ascii_case(&format!("http://{a}")))
        {
            return Err(forbidden(format!(
                "Origin `{o}` is not this server: only its own page may send requests"
            )));
        }
        // The scheme's name is case-insensitive (RFC 9110 §11.1). Every token a request
        // carries must be right, wherever it carries one.
        let bearer = get("Authorization").map(|a| match a.split_once(' ') {
            Some((scheme, t)) if scheme.eq_ignore_ascii_case("Bearer") => t.trim().to_string(),
            _ => String::new(),
        });
        let given: Vec<String> = bearer
            .into_iter()
            .chain(
                query
                    .iter()
                    .filter(|(k, _)| k == "token")
                    .map(|(_, v)| v.clone()),
            )
            .collect();
        if given.is_empty() {
            return Err(forbidden(
                "no token: use the address `wavedb edit` printed (it ends in ?token=…), or send `Authorization: Bearer TOKEN`"
                    .into(),
            ));
        }
        if given.iter().all(|t| same_secret(t, &self.token)) {
            Ok(())
        } else {
            Err(forbidden(
                "wrong token: use the address `wavedb edit` printed".into(),
            ))
        }
    }

    fn answer(&self, req: &Request) -> Answer {
        let (path, q) = req.target.split_once('?').unwrap_or((&req.target, ""));
        let query = query_pairs(q);
        if let Err(e) = self.check(req, &query) {
            return Answer::error(e);
        }
        let want = |m: &'static str| -> Result<(), EditError> {
            if req.method == m {
                Ok(())
            } else {
                Err(EditError::new(405, format!("{path} takes {m}, not {}", req.method)).allow(m))
            }
        };
        let result = match path {
            "/" => want("GET").map(|()| self.page()),
            "/api/state" => want("GET").map(|()| Answer::json(200, &self.session.state())),
            "/api/select" => want("POST").and_then(|()| self.select(&req.body)),
            "/api/mesh" => want("GET").and_then(|()| self.mesh(&query)),
            "/api/save" => want("POST").and_then(|()| self.save()),
            _ => Err(EditError::new(
                404,
                format!("no {path} here: the API is /api/state, /api/select, /api/mesh, /api/save"),
            )),
        };
        result.unwrap_or_else(Answer::error)
    }

    fn page(&self) -> Answer {
        let nonce = random_hex(16);
        Answer {
            status: 200,
            body: super::page::html(&nonce).into_bytes(),
            content_type: "text/html; charset=utf-8",
            headers: vec![("Content-Security-Policy".into(), super::page::csp(&nonce))],
        }
    }

    fn select(&self, body: &[u8]) -> Result<Answer, EditError> {
        let (edit, seq) = self.session.apply(body)?;
        Ok(Answer {
            status: 200,
            body: edit.json.clone(),
            content_type: "application/json",
            headers: Vec::new(),
        }
        .with("X-Wavedb-Digest", edit.digest.clone())
        .with("X-Wavedb-Seq", seq.to_string())
        .with(
            "X-Wavedb-Cache",
            if edit.status == crate::engine::exec::Status::Hit {
                "hit"
            } else {
                "ran"
            },
        )
        .with("Server-Timing", format!("select;dur={:.2}", edit.millis)))
    }

    fn mesh(&self, query: &[(String, String)]) -> Result<Answer, EditError> {
        let start = Instant::now();
        let (mut frame, mut format, mut digest, mut seq) = (None, "bin".to_string(), None, None);
        let mut seen = std::collections::HashSet::new();
        for (k, v) in query {
            if k != "token" && !seen.insert(k.as_str()) {
                return Err(EditError::bad(format!(
                    "`{k}` is given twice: give each query parameter once"
                )));
            }
            match k.as_str() {
                "frame" => {
                    frame = Some(v.parse::<usize>().map_err(|_| {
                        EditError::bad(format!(
                            "frame={v}: give a frame number, a whole number ≥ 0"
                        ))
                    })?)
                }
                "format" => format = v.clone(),
                "digest" => digest = Some(v.clone()),
                "seq" => {
                    seq = Some(
                        v.parse::<u64>()
                            .ok()
                            .filter(|&s| s <= super::MAX_SEQ)
                            .ok_or_else(|| {
                                EditError::bad(format!(
                                    "seq={v}: give the edit's sequence number, a whole number \
                                     from 0 to {}",
                                    super::MAX_SEQ
                                ))
                            })?,
                    )
                }
                "token" => {}
                _ => {
                    return Err(EditError::bad(format!(
                        "unknown query parameter `{k}`: /api/mesh takes frame, format, digest and seq"
                    )));
                }
            }
        }
        let frame = frame.ok_or_else(|| EditError::bad("/api/mesh needs frame=N"))?;
        // A download is the frame's file of a batch run, in the stage's up axis.
        let file_format = match format.as_str() {
            "bin" => None,
            "ply" => Some(MeshFormat::Ply),
            "obj" => Some(MeshFormat::Obj),
            _ => {
                return Err(EditError::bad(format!(
                    "format={format}: give bin (the page's layout), ply or obj"
                )));
            }
        };
        let superseded = |seq: Option<u64>| match seq {
            Some(s) if s < self.session.seq() => Err(EditError::new(
                409,
                format!(
                    "superseded: edit {} was applied after edit {s}",
                    self.session.seq()
                ),
            )),
            _ => Ok(()),
        };
        superseded(seq)?;
        let edit = match &digest {
            Some(d) => self.session.recent(d).ok_or_else(|| {
                EditError::new(
                    404,
                    format!("no recent selection has digest {d}: POST /api/select first"),
                )
            })?,
            None => self.session.current(),
        };
        let pass = self.meshing.enter();
        let queued = millis(start);
        let start = Instant::now();
        // An edit that arrived while this request waited makes it stale.
        superseded(seq)?;
        let mesh = self.session.mesh(&edit, frame)?;
        // An edit that arrived while this frame was meshed makes it stale: drop it.
        superseded(seq)?;
        let time = self
            .session
            .frames()
            .ok()
            .and_then(|(f, t)| f.binary_search(&frame).ok().map(|k| t[k]))
            .unwrap_or(f64::NAN);
        let content_type = if format == "obj" {
            "text/plain; charset=utf-8"
        } else {
            "application/octet-stream"
        };
        let body = match file_format {
            None => super::mesh_bin(frame, &mesh),
            Some(f) => f.encode(&mesh, self.session.up_axis()),
        };
        drop((mesh, pass));
        Ok(Answer {
            status: 200,
            body,
            content_type,
            headers: Vec::new(),
        }
        .with("X-Wavedb-Frame", frame.to_string())
        .with("X-Wavedb-Time", time.to_string())
        .with("X-Wavedb-Digest", edit.digest.clone())
        .with(
            "Server-Timing",
            format!("mesh;dur={}, queue;dur={queued}", millis(start)),
        ))
    }

    fn save(&self) -> Result<Answer, EditError> {
        let (path, node, key) = self.session.save()?;
        Ok(Answer::json(
            200,
            &serde_json::json!({"path": path.display().to_string(), "node": node, "key": key}),
        ))
    }
}

/// The page's address on a server bound to `addr`. An unspecified address listens on
/// loopback too; any other is reached as bound (`[::1]:PORT` for `--bind ::1`).
fn page_url(addr: SocketAddr, token: &str) -> String {
    let host = match addr.ip() {
        std::net::IpAddr::V4(ip) if ip.is_unspecified() => format!("127.0.0.1:{}", addr.port()),
        std::net::IpAddr::V6(ip) if ip.is_unspecified() => format!("[::1]:{}", addr.port()),
        _ => addr.to_string(),
    };
    format!("http://{host}/?token={token}")
}

/// The response for `a`, with the headers every answer carries.
fn finish(a: Answer) -> Response {
    let mut headers = vec![
        ("Content-Type".to_string(), a.content_type.to_string()),
        ("Cache-Control".into(), "no-store".into()),
        ("X-Content-Type-Options".into(), "nosniff".into()),
        ("Referrer-Policy".into(), "no-referrer".into()),
        ("X-Frame-Options".into(), "DENY".into()),
    ];
    headers.extend(a.headers);
    Response {
        status: a.status,
        headers,
        body: a.body,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_compare_whole() {
        assert!(same_secret("abc", "abc"));
        assert!(!same_secret("abc", "abd"));
        assert!(!same_secret("abc", "abcd"));
    }

    /// Two may be inside at once, a third waits until one leaves. A gate too strict fails
    /// the first wait (5 s); one too lax lets the third in during the 100 ms it must wait.
    #[test]
    fn a_gate_lets_n_through_at_once() {
        use std::sync::mpsc::{RecvTimeoutError, channel};
        use std::time::Duration;
        let gate = Gate::new(2);
        let first = gate.enter();
        std::thread::scope(|s| {
            let (tx, rx) = channel();
            let (release, released) = channel::<()>();
            let tx2 = tx.clone();
            let g = &gate;
            s.spawn(move || {
                let _second = g.enter();
                tx2.send("second").unwrap();
                released.recv().unwrap();
            });
            assert_eq!(rx.recv_timeout(Duration::from_secs(5)), Ok("second"));
            s.spawn(move || {
                let _third = g.enter();
                tx.send("third").unwrap();
            });
            assert_eq!(
                rx.recv_timeout(Duration::from_millis(100)),
                Err(RecvTimeoutError::Timeout),
                "a third is let in while two are inside"
            );
            release.send(()).unwrap();
            assert_eq!(rx.recv_timeout(Duration::from_secs(5)), Ok("third"));
        });
        drop(first);
        assert_eq!(*gate.free.lock().unwrap(), 2, "every pass given back");
    }

    #[test]
    fn the_printed_address_is_one_that_answers() {
        let url = |a: &str| page_url(a.parse().unwrap(), "T");
        assert_eq!(url("127.0.0.1:80"), "http://127.0.0.1:80/?token=T");
        assert_eq!(url("127.0.0.2:80"), "http://127.0.0.2:80/?token=T");
        assert_eq!(url("[::1]:80"), "http://[::1]:80/?token=T");
        assert_eq!(url("0.0.0.0:80"), "http://127.0.0.1:80/?token=T");
        assert_eq!(url("[::]:80"), "http://[::1]:80/?token=T");
        assert_eq!(url("192.0.2.7:80"), "http://192.0.2.7:80/?token=T");
    }

    #[test]
    fn queries_decode() {
        assert_eq!(
            query_pairs("frame=3&token=a%2Fb&x"),
            vec![
                ("frame".into(), "3".into()),
                ("token".into(), "a/b".into()),
                ("x".into(), String::new())
            ]
        );
        assert_eq!(percent_decode("%zz%4"), "%zz%4");
    }
}

//! A small HTTP/1.1 server for the editor: one request per connection, bounded in every
//! dimension a client controls (head size, header count, body size, time, open connections),
//! so no request can make it allocate more than it allows or wait forever: a body declared
//! larger than the limit is refused unread, never buffered (test
//! `thousands_of_random_and_malformed_requests_leave_it_answering_and_the_cache_sound`), and a
//! request not received whole within [`TIMEOUT`] of its connection is dropped, however slowly
//! its bytes trickle in (test `a_client_sending_slowly_is_cut_off_at_the_deadline`), as is
//! an answer not taken at a least rate (test `a_client_reading_slowly_is_cut_off`). Slow
//! senders holding every connection make room for a new one (test
//! `slow_senders_holding_every_slot_make_room_for_a_whole_request`). The editor needs
//! neither keep-alive nor chunked bodies, so it has neither.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Largest request head (request line and headers).
const MAX_HEAD: usize = 16 << 10;
/// Most headers in a request.
const MAX_HEADERS: usize = 64;
/// Most connections served at once. One more closes the oldest still sending its request,
/// or when there is none is answered 503 at once.
const MAX_CONNECTIONS: usize = 64;
/// How long a client may take to send its whole request, and to take an answer beyond the
/// time it needs at the slowest rate allowed (`MIN_RATE`).
pub const TIMEOUT: Duration = Duration::from_secs(10);
/// The slowest rate, in bytes a second, at which a client may take an answer: a frame of a
/// few hundred MB may take minutes, but a reader that stops does not hold its thread.
const MIN_RATE: f64 = (256 << 10) as f64;

/// Headers a request may carry once: a second `Host` or `Origin` could name another server
/// than the one checked, and a second token another client.
const SINGLE: [&str; 4] = ["Host", "Origin", "Authorization", "Content-Length"];

/// A stream whose reads and writes fail once `deadline` has passed: the socket's own
/// timeout bounds one of them, this bounds them all.
struct Deadline {
    stream: TcpStream,
    deadline: Instant,
}

impl Deadline {
    /// The time left, or the error of having none.
    fn left(&self) -> std::io::Result<Duration> {
        let left = self.deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        Ok(left)
    }
}

/// A socket timeout's error as the deadline's.
fn timed_out(e: std::io::Error) -> std::io::Error {
    match e.kind() {
        std::io::ErrorKind::WouldBlock => std::io::ErrorKind::TimedOut.into(),
        _ => e,
    }
}

impl Read for Deadline {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.stream.set_read_timeout(Some(self.left()?))?;
        self.stream.read(buf).map_err(timed_out)
    }
}

impl Write for Deadline {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.stream.set_write_timeout(Some(self.left()?))?;
        self.stream.write(buf).map_err(timed_out)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.stream.flush()
    }
}

/// The refusal of a request that could not be read.
fn unreadable(e: std::io::Error, otherwise: impl FnOnce() -> Refused) -> Refused {
    match e.kind() {
        std::io::ErrorKind::TimedOut => Refused(
            408,
            "the request did not arrive whole in time: send it at once".into(),
        ),
        _ => otherwise(),
    }
}

/// A request as received.
#[derive(Debug, Clone)]
pub struct Request {
    /// `GET`, `POST`, ...
    pub method: String,
    /// The request target: path and query.
    pub target: String,
    /// Header names and values, in order.
    pub headers: Vec<(String, String)>,
    /// The body (its `Content-Length` bytes).
    pub body: Vec<u8>,
}

impl Request {
    /// The first header called `name` (case-insensitive).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }
}

/// An answer.
#[derive(Debug, Clone)]
pub struct Response {
    /// HTTP status code.
    pub status: u16,
    /// Headers besides `Content-Length` and `Connection`.
    pub headers: Vec<(String, String)>,
    /// The body.
    pub body: Vec<u8>,
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        409 => "Conflict",
        413 => "Content Too Large",
        431 => "Request Header Fields Too Large",
        500 => "Internal Server Error",
        501 => "Not Implemented",
        503 => "Service Unavailable",
        _ => "",
    }
}

/// A request that cannot be read: the status and a message for the client.
#[derive(Debug, Clone, PartialEq)]
pub struct Refused(pub u16, pub String);

/// Reads one line of the head, counting it against the head's size.
fn line(r: &mut impl BufRead, left: &mut usize) -> Result<String, Refused> {
    let mut buf = Vec::new();
    let n = r
        .by_ref()
        .take(*left as u64 + 1)
        .read_until(b'\n', &mut buf)
        .map_err(|e| unreadable(e, || Refused(400, "cannot read the request".into())))?;
    if n > *left {
        return Err(Refused(
            431,
            format!("the request head is over {MAX_HEAD} bytes"),
        ));
    }
    *left -= n;
    if buf.last() != Some(&b'\n') {
        return Err(Refused(400, "the request ends before its head does".into()));
    }
    buf.pop();
    if buf.last() == Some(&b'\r') {
        buf.pop();
    }
    String::from_utf8(buf).map_err(|_| Refused(400, "the request head is not UTF-8".into()))
}

/// Reads a request whose body is at most `max_body` bytes.
pub fn read_request(r: &mut impl BufRead, max_body: usize) -> Result<Request, Refused> {
    let mut left = MAX_HEAD;
    let first = line(r, &mut left)?;
    let mut parts = first.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(Refused(
            400,
            "the request line is not `METHOD TARGET HTTP/1.1`".into(),
        ));
    };
    let token = |s: &str| {
        !s.is_empty()
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"!#$%&'*+-.^_`|~".contains(&b))
    };
    if !token(method) || !target.starts_with('/') || !matches!(version, "HTTP/1.1" | "HTTP/1.0") {
        return Err(Refused(
            400,
            "the request line is not `METHOD TARGET HTTP/1.1`".into(),
        ));
    }
    let mut headers = Vec::new();
    loop {
        let l = line(r, &mut left)?;
        if l.is_empty() {
            break;
        }
        let Some((k, v)) = l.split_once(':').filter(|(k, _)| token(k)) else {
            return Err(Refused(400, format!("a malformed header line: {l:?}")));
        };
        if let Some(one) = SINGLE.iter().find(|s| s.eq_ignore_ascii_case(k))
            && headers
                .iter()
                .any(|(h, _): &(String, String)| h.eq_ignore_ascii_case(k))
        {
            return Err(Refused(400, format!("more than one {one} header")));
        }
        headers.push((k.to_string(), v.trim().to_string()));
        if headers.len() > MAX_HEADERS {
            return Err(Refused(431, format!("more than {MAX_HEADERS} headers")));
        }
    }
    let req = Request {
        method: method.to_string(),
        target: target.to_string(),
        headers,
        body: Vec::new(),
    };
    if req.header("Transfer-Encoding").is_some() {
        return Err(Refused(
            501,
            "a body must come with Content-Length, not Transfer-Encoding".into(),
        ));
    }
    let len = match req.header("Content-Length") {
        None => 0,
        Some(n) => n
            .parse::<usize>()
            .ok()
            .filter(|_| n.bytes().all(|b| b.is_ascii_digit()))
            .ok_or_else(|| Refused(400, format!("Content-Length `{n}` is not a byte count")))?,
    };
    if len > max_body {
        return Err(Refused(
            413,
            format!("the body is over {max_body} bytes: an edit is a small JSON object"),
        ));
    }
    let mut body = vec![0; len];
    r.read_exact(&mut body).map_err(|e| {
        unreadable(e, || {
            Refused(400, format!("the body ends before its {len} bytes"))
        })
    })?;
    Ok(Request { body, ..req })
}

/// Writes `resp` and closes the exchange (`Connection: close`).
pub fn write_response(w: &mut impl Write, resp: &Response) -> std::io::Result<()> {
    let mut head = format!("HTTP/1.1 {} {}\r\n", resp.status, reason(resp.status));
    for (k, v) in &resp.headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str(&format!(
        "Content-Length: {}\r\nConnection: close\r\n\r\n",
        resp.body.len()
    ));
    w.write_all(head.as_bytes())?;
    w.write_all(&resp.body)?;
    w.flush()
}

/// A listening socket and the connections it serves.
pub struct Listener {
    socket: TcpListener,
    addr: SocketAddr,
    active: Arc<AtomicUsize>,
    /// The connections still sending their request, oldest first, by a serial number.
    sending: Mutex<VecDeque<(u64, TcpStream)>>,
    timeout: Duration,
    min_rate: f64,
}

impl Listener {
    /// Binds `addr` (port 0: a free one).
    pub fn bind(addr: SocketAddr) -> std::io::Result<Listener> {
        let socket = TcpListener::bind(addr)?;
        let addr = socket.local_addr()?;
        Ok(Listener {
            socket,
            addr,
            active: Arc::new(AtomicUsize::new(0)),
            sending: Mutex::new(VecDeque::new()),
            timeout: TIMEOUT,
            min_rate: MIN_RATE,
        })
    }

    /// Gives each request `t` instead of [`TIMEOUT`] to arrive whole, and each answer `t`
    /// more than it takes at the slowest rate allowed.
    pub fn with_timeout(self, t: Duration) -> Listener {
        Listener { timeout: t, ..self }
    }

    /// Lets a client take answers no slower than `bytes_per_second` instead of [`MIN_RATE`].
    #[cfg(test)]
    fn with_min_rate(self, bytes_per_second: f64) -> Listener {
        Listener {
            min_rate: bytes_per_second,
            ..self
        }
    }

    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Serves every connection on a thread of its own with `handle` (or a `Refused`
    /// answer made by `refusal`) until `stop` is set; then waits for the requests in progress.
    pub fn serve<H, E>(&self, stop: &AtomicBool, max_body: usize, handle: H, refusal: E)
    where
        H: Fn(&Request) -> Response + Sync,
        E: Fn(Refused) -> Response + Sync,
    {
        std::thread::scope(|s| {
            // Accepting blocks; a connection of our own wakes it once `stop` is set.
            s.spawn(|| {
                while !stop.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(50));
                }
                let wake = if self.addr.ip().is_unspecified() {
                    SocketAddr::new(std::net::Ipv4Addr::LOCALHOST.into(), self.addr.port())
                } else {
                    self.addr
                };
                let _ = TcpStream::connect_timeout(&wake, Duration::from_secs(1));
            });
            for (serial, conn) in (0u64..).zip(self.socket.incoming()) {
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                let Ok(stream) = conn else { continue };
                if self.active.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                    // Slow senders must not lock out a request that arrives whole: the one
                    // that has been sending longest makes room (its thread ends at once).
                    let oldest = self.sending.lock().expect("sending").pop_front();
                    if let Some((_, slow)) = oldest {
                        let _ = slow.shutdown(std::net::Shutdown::Both);
                    } else {
                        self.active.fetch_sub(1, Ordering::SeqCst);
                        let mut stream = stream;
                        let _ = stream.set_write_timeout(Some(TIMEOUT));
                        let _ = write_response(
                            &mut stream,
                            &refusal(Refused(503, "too many connections at once: retry".into())),
                        );
                        continue;
                    }
                }
                // Listed here, in the order accepted, so the oldest is first.
                if let Ok(listed) = stream.try_clone() {
                    self.sending
                        .lock()
                        .expect("sending")
                        .push_back((serial, listed));
                }
                let (handle, refusal, active) = (&handle, &refusal, &self.active);
                let limits = (self.timeout, self.min_rate);
                let sending = &self.sending;
                s.spawn(move || {
                    serve_one(stream, serial, sending, max_body, limits, handle, refusal);
                    active.fetch_sub(1, Ordering::SeqCst);
                });
            }
        });
    }
}

/// Serves connection number `serial`, taking it off `sending` once its request came: the
/// request must arrive within `timeout`, and the answer be taken within `timeout` more than
/// it takes at `min_rate` bytes a second.
fn serve_one(
    stream: TcpStream,
    serial: u64,
    sending: &Mutex<VecDeque<(u64, TcpStream)>>,
    max_body: usize,
    (timeout, min_rate): (Duration, f64),
    handle: &(dyn Fn(&Request) -> Response + Sync),
    refusal: &(dyn Fn(Refused) -> Response + Sync),
) {
    let _ = stream.set_nodelay(true);
    let unlist = || {
        sending
            .lock()
            .expect("sending")
            .retain(|(other, _)| *other != serial)
    };
    let Ok(read_half) = stream.try_clone() else {
        unlist();
        return;
    };
    let mut reader = BufReader::new(Deadline {
        stream: read_half,
        deadline: Instant::now() + timeout,
    });
    let request = read_request(&mut reader, max_body);
    unlist();
    let resp = match request {
        Ok(req) => handle(&req),
        Err(r) => refusal(r),
    };
    let answer_time = Duration::from_secs_f64(resp.body.len() as f64 / min_rate);
    let mut w = Deadline {
        deadline: Instant::now() + timeout + answer_time,
        stream,
    };
    let _ = write_response(&mut w, &resp);
    let w = w.stream;
    // A lingering close: a socket closed with unread input resets the connection, which can
    // destroy the answer before the client reads it (a refused body, say). So the rest of the
    // client's input is read and dropped, a bounded amount for a bounded time.
    let _ = w.shutdown(std::net::Shutdown::Write);
    reader.get_mut().deadline = Instant::now() + Duration::from_secs(1);
    let mut sink = [0u8; 16 << 10];
    let mut drained = 0usize;
    while drained < LINGER_BYTES {
        match reader.read(&mut sink) {
            Ok(0) | Err(_) => break,
            Ok(n) => drained += n,
        }
    }
}

/// The most input read and dropped after an answer (see `serve_one`).
const LINGER_BYTES: usize = 16 << 20;

#[cfg(test)]
mod tests {
    use super::*;

    fn read(raw: &str) -> Result<Request, Refused> {
        read_request(&mut std::io::Cursor::new(raw.as_bytes().to_vec()), 100)
    }

    #[test]
    fn a_request_reads_with_its_body() {
        let r =
            read("POST /api/select?x=1 HTTP/1.1\r\nHost: a\r\nContent-Length: 4\r\n\r\nabcdEXTRA")
                .unwrap();
        assert_eq!(
            (r.method.as_str(), r.target.as_str()),
            ("POST", "/api/select?x=1")
        );
        assert_eq!(r.header("host"), Some("a"));
        assert_eq!(r.body, b"abcd");
    }

    #[test]
    fn what_cannot_be_read_is_refused_with_a_status() {
        let status = |raw: &str| read(raw).unwrap_err().0;
        assert_eq!(status("GET / HTTP/1.1\r\nContent-Length: 101\r\n\r\n"), 413);
        assert_eq!(
            status("GET / HTTP/1.1\r\nContent-Length: 99999999999999999999\r\n\r\n"),
            400
        );
        assert_eq!(status("GET / HTTP/1.1\r\nContent-Length: -1\r\n\r\n"), 400);
        assert_eq!(
            status("GET / HTTP/1.1\r\nContent-Length: 1\r\nContent-Length: 1\r\n\r\nx"),
            400
        );
        assert_eq!(status("GET / HTTP/1.1\r\nContent-Length: +1\r\n\r\nx"), 400);
        for h in ["Host", "origin", "AUTHORIZATION"] {
            let raw = format!("GET / HTTP/1.1\r\n{h}: a\r\nX: 1\r\n{h}: b\r\n\r\n");
            assert_eq!(
                read(&raw).unwrap_err(),
                Refused(
                    400,
                    format!(
                        "more than one {}",
                        SINGLE.iter().find(|s| s.eq_ignore_ascii_case(h)).unwrap()
                    ) + " header"
                )
            );
        }
        assert_eq!(status("GET / HTTP/1.1\r\nContent-Length: 5\r\n\r\nab"), 400);
        assert_eq!(
            status("GET / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n"),
            501
        );
        assert_eq!(status("GET /\r\n\r\n"), 400);
        assert_eq!(status("GET x HTTP/1.1\r\n\r\n"), 400);
        assert_eq!(status("G\0T / HTTP/1.1\r\n\r\n"), 400);
        assert_eq!(status("GET / HTTP/2\r\n\r\n"), 400);
        assert_eq!(status("GET / HTTP/1.1\r\nno colon\r\n\r\n"), 400);
        assert_eq!(status("GET / HTTP/1.1\r\nHost: a"), 400);
        assert_eq!(
            status(&format!(
                "GET / HTTP/1.1\r\nX: {}\r\n\r\n",
                "a".repeat(MAX_HEAD)
            )),
            431
        );
        let many: String = (0..=MAX_HEADERS).map(|i| format!("X{i}: 1\r\n")).collect();
        assert_eq!(status(&format!("GET / HTTP/1.1\r\n{many}\r\n")), 431);
    }

    /// Runs `client` against `l` serving `body` to every request (and its refusals as
    /// they are), then stops the server; returns what `client` returned.
    fn serving<T>(l: &Listener, body: &[u8], client: impl FnOnce(SocketAddr) -> T) -> T {
        let stop = AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                l.serve(
                    &stop,
                    100,
                    |_| Response {
                        status: 200,
                        headers: vec![],
                        body: body.to_vec(),
                    },
                    |Refused(status, m)| Response {
                        status,
                        headers: vec![],
                        body: m.into_bytes(),
                    },
                )
            });
            let out = client(l.addr());
            stop.store(true, Ordering::SeqCst);
            out
        })
    }

    /// A request whose bytes come one at a time, each well within a read's timeout, is cut
    /// off when the whole request's time is up: without the deadline it would arrive whole
    /// and be answered 200.
    #[test]
    fn a_client_sending_slowly_is_cut_off_at_the_deadline() {
        let l = Listener::bind("127.0.0.1:0".parse().unwrap())
            .unwrap()
            .with_timeout(Duration::from_millis(300));
        let answer = serving(&l, b"ok", |addr| {
            let mut c = TcpStream::connect(addr).unwrap();
            let request = b"GET / HTTP/1.1\r\nHost: a\r\nX-Padding: 0123456789\r\n\r\n";
            for b in request {
                // The server closing its side ends the trickle early.
                if c.write_all(&[*b]).is_err() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(40));
            }
            let mut answer = String::new();
            let _ = c.read_to_string(&mut answer);
            answer
        });
        assert!(
            answer.starts_with("HTTP/1.1 408") && answer.contains("in time"),
            "{answer:?}"
        );
    }

    #[test]
    fn a_client_reading_slowly_is_cut_off() {
        const BODY: usize = 64 << 20;
        // 1 s plus 2 s at 32 MiB/s to take the answer.
        let l = Listener::bind("127.0.0.1:0".parse().unwrap())
            .unwrap()
            .with_timeout(Duration::from_secs(1))
            .with_min_rate((32 << 20) as f64);
        let (whole, cut) = serving(&l, &vec![b'x'; BODY], |addr| {
            // Reads a little, stops for `stall`, then takes the rest as fast as it comes.
            let get = |stall: Duration| {
                let mut c = TcpStream::connect(addr).unwrap();
                c.write_all(b"GET / HTTP/1.1\r\nHost: a\r\n\r\n").unwrap();
                let mut buf = vec![0u8; 64 << 10];
                let mut got = c.read(&mut buf).unwrap_or(0);
                std::thread::sleep(stall);
                while let Ok(n @ 1..) = c.read(&mut buf) {
                    got += n;
                }
                got
            };
            // One that keeps up takes the whole answer: the limit is not too strict.
            let whole = get(Duration::ZERO);
            // One that stops past the deadline gets what the sockets had buffered.
            (whole, get(Duration::from_secs(4)))
        });
        assert!(whole > BODY, "{whole}");
        assert!(cut < BODY, "{cut} of {BODY} bytes");
    }

    #[test]
    fn slow_senders_holding_every_slot_make_room_for_a_whole_request() {
        let l = Listener::bind("127.0.0.1:0".parse().unwrap())
            .unwrap()
            .with_timeout(Duration::from_secs(5));
        let (answer, closed, first, open) = serving(&l, b"ok", |addr| {
            // Every slot taken by a request that has begun and not ended.
            let mut slow: Vec<TcpStream> = (0..MAX_CONNECTIONS)
                .map(|_| {
                    let mut c = TcpStream::connect(addr).unwrap();
                    c.write_all(b"GET / HTTP/1.1\r\nHost: a\r\n").unwrap();
                    c
                })
                .collect();
            while l.sending.lock().unwrap().len() < MAX_CONNECTIONS {
                std::thread::sleep(Duration::from_millis(5));
            }
            let mut c = TcpStream::connect(addr).unwrap();
            c.write_all(b"GET / HTTP/1.1\r\nHost: a\r\n\r\n").unwrap();
            let mut answer = String::new();
            let _ = c.read_to_string(&mut answer);
            // The oldest was closed without an answer (its deadline would have given 408);
            // the others are still open.
            slow[0]
                .set_read_timeout(Some(Duration::from_secs(4)))
                .unwrap();
            let mut first = Vec::new();
            let closed = slow[0].read_to_end(&mut first);
            slow[1]
                .set_read_timeout(Some(Duration::from_millis(100)))
                .unwrap();
            let open = slow[1].read(&mut [0u8; 16]);
            // Closed before the server waits for them to end.
            slow.clear();
            (answer, closed, first, open)
        });
        assert!(answer.starts_with("HTTP/1.1 200"), "{answer:?}");
        let reset = |e: &std::io::Error| e.kind() == std::io::ErrorKind::ConnectionReset;
        assert!(
            closed.as_ref().map_or_else(reset, |_| true) && first.is_empty(),
            "{closed:?} {first:?}"
        );
        let waiting = |e: &std::io::Error| {
            matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            )
        };
        assert!(open.as_ref().is_err_and(waiting), "{open:?}");
    }

    #[test]
    fn a_response_states_its_length_and_closes() {
        let mut out = Vec::new();
        let resp = Response {
            status: 404,
            headers: vec![("Content-Type".into(), "text/plain".into())],
            body: b"no".to_vec(),
        };
        write_response(&mut out, &resp).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "HTTP/1.1 404 Not Found\r\nContent-Type: text/plain\r\nContent-Length: 2\r\nConnection: close\r\n\r\nno"
        );
    }
}

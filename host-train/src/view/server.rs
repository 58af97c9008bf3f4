//! The view's local web server (`tiny_http`: a small synchronous HTTP/1.1
//! server, one thread per request, which is all a page on localhost needs).
//!
//! It serves the page (`page.html`, embedded in the binary) and the
//! flights, nothing else:
//!
//! | path | what |
//! |---|---|
//! | `/` | the page |
//! | `/api/flights` | `{live, done, flights: [header], slots: [count]}` |
//! | `/api/slots?flight=I&from=K` | flight `I`'s slots from index `K` (JSON) |
//! | `/api/frame?k=K` | the drawing after `K` slots ([`super::draw::frame`], SVG) |
//! | `/api/events` | server-sent events: each new slot of a live flight with its view and drawing, then `done` |
//!
//! Any other path is 404 and any method but GET 405.

use std::io::Write;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use serde::Serialize;

use super::{draw, Flight, FlightBuilder, SlotView, ViewError};

/// The page, embedded.
pub const PAGE: &str = include_str!("page.html");

/// What the server shows: the flights, and for a live one whether it ended.
#[derive(Debug)]
pub struct ViewState {
    /// The flights (two side by side at most).
    pub flights: Vec<Flight>,
    /// A live flight: its slots arrive while the page is open.
    pub live: bool,
    /// The live flight ended (always true for a replay).
    pub done: bool,
    /// Event streams open that have not sent `done` yet.
    pub streams: usize,
}

/// The state shared with the request threads.
pub struct Shared {
    state: Mutex<ViewState>,
    changed: Condvar,
}

impl Shared {
    /// A replay of `flights`.
    pub fn replay(flights: Vec<Flight>) -> Arc<Shared> {
        Arc::new(Shared {
            state: Mutex::new(ViewState {
                flights,
                live: false,
                done: true,
                streams: 0,
            }),
            changed: Condvar::new(),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, ViewState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A live flight fed slot by slot (from a bridge or a simulated vehicle
/// hook) and shown as it flies.
pub struct Live {
    builder: Mutex<FlightBuilder>,
    shared: Arc<Shared>,
}

impl Live {
    /// A live flight over `builder`'s field.
    pub fn new(builder: FlightBuilder) -> Arc<Live> {
        let shared = Arc::new(Shared {
            state: Mutex::new(ViewState {
                flights: vec![builder.flight().clone()],
                live: true,
                done: false,
                streams: 0,
            }),
            changed: Condvar::new(),
        });
        Arc::new(Live {
            builder: Mutex::new(builder),
            shared,
        })
    }

    /// What the server serves.
    pub fn shared(&self) -> Arc<Shared> {
        self.shared.clone()
    }

    /// Scores the next slot and tells the pages; a slot that cannot be
    /// scored (past the episode, a non-finite position) is left out and
    /// the error returned.
    pub fn push(
        &self,
        position_m: [f32; 2],
        p_u_w: f32,
        target_m: [f32; 2],
    ) -> Result<(), ViewError> {
        let view = {
            let mut b = self.builder.lock().unwrap_or_else(|p| p.into_inner());
            b.score(position_m, p_u_w, target_m)?
        };
        let mut st = self.shared.lock();
        if let Some(f) = st.flights.first_mut() {
            f.slots.push(view);
        }
        drop(st);
        self.shared.changed.notify_all();
        Ok(())
    }

    /// The flight ended: the pages get `done` and keep what they have.
    /// Waits up to `wait` for every open page to have been told.
    pub fn finish(&self, wait: Duration) {
        let mut st = self.shared.lock();
        st.done = true;
        self.shared.changed.notify_all();
        let t0 = std::time::Instant::now();
        while st.streams > 0 {
            let left = wait.saturating_sub(t0.elapsed());
            if left.is_zero() {
                break;
            }
            st = self
                .shared
                .changed
                .wait_timeout(st, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

#[derive(Serialize)]
struct FlightsReply<'a> {
    live: bool,
    done: bool,
    flights: Vec<&'a super::FlightHeader>,
    slots: Vec<usize>,
}

fn flights_json(st: &ViewState) -> String {
    serde_json::to_string(&FlightsReply {
        live: st.live,
        done: st.done,
        flights: st.flights.iter().map(|f| &f.header).collect(),
        slots: st.flights.iter().map(|f| f.slots.len()).collect(),
    })
    .expect("plain data serialises")
}

/// One live slot as the events stream sends it.
#[derive(Serialize)]
struct SlotEvent<'a> {
    flight: usize,
    index: usize,
    slot: &'a SlotView,
    svg: String,
}

/// The body of `/api/events`, event by event: [`Events::next_chunk`]
/// blocks until there is something new.
struct Events {
    shared: Arc<Shared>,
    sent: Vec<usize>,
    ended: bool,
}

impl Events {
    fn next_chunk(&mut self) -> Option<Vec<u8>> {
        let mut st = self.shared.lock();
        loop {
            for (i, f) in st.flights.iter().enumerate() {
                if self.sent.len() <= i {
                    self.sent.push(0);
                }
                if self.sent[i] < f.slots.len() {
                    let index = self.sent[i];
                    self.sent[i] += 1;
                    let ev = SlotEvent {
                        flight: i,
                        index,
                        slot: &f.slots[index],
                        svg: draw::frame(&st.flights, index + 1).to_svg(),
                    };
                    let json = serde_json::to_string(&ev).expect("plain data serialises");
                    return Some(format!("event: slot\ndata: {json}\n\n").into_bytes());
                }
            }
            if st.done {
                if self.ended {
                    return None;
                }
                self.ended = true;
                return Some(b"event: done\ndata: {}\n\n".to_vec());
            }
            // a comment every 15 s keeps idle connections open
            let (g, timeout) = self
                .shared
                .changed
                .wait_timeout(st, Duration::from_secs(15))
                .unwrap_or_else(|p| p.into_inner());
            st = g;
            if timeout.timed_out() {
                return Some(b": keep-alive\n\n".to_vec());
            }
        }
    }
}

/// A running server.
pub struct Server {
    server: Arc<tiny_http::Server>,
    addr: std::net::SocketAddr,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// The address it listens on (the port chosen where `:0` was asked).
    pub fn addr(&self) -> std::net::SocketAddr {
        self.addr
    }

    /// Blocks until the server stops (never, unless [`Server::stop`]).
    pub fn join(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Stops accepting requests.
    pub fn stop(&self) {
        self.server.unblock();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.server.unblock();
    }
}

fn header(name: &str, value: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("an ASCII header")
}

fn query(url: &str, key: &str) -> Option<usize> {
    let q = url.split_once('?')?.1;
    q.split('&')
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == key)
        .and_then(|(_, v)| v.parse().ok())
}

fn respond(req: tiny_http::Request, shared: &Arc<Shared>) {
    use tiny_http::{Method, Response};
    let text = |body: String, kind: &str, code: u16| {
        Response::from_string(body)
            .with_status_code(code)
            .with_header(header("Content-Type", kind))
            .with_header(header("Cache-Control", "no-store"))
    };
    if *req.method() != Method::Get {
        let _ = req.respond(text("only GET\n".into(), "text/plain", 405));
        return;
    }
    let url = req.url().to_owned();
    let path = url.split('?').next().unwrap_or_default();
    let reply = match path {
        "/" | "/index.html" => text(PAGE.into(), "text/html; charset=utf-8", 200),
        "/api/flights" => text(flights_json(&shared.lock()), "application/json", 200),
        "/api/slots" => {
            let st = shared.lock();
            let i = query(&url, "flight").unwrap_or(0);
            let from = query(&url, "from").unwrap_or(0);
            match st.flights.get(i) {
                Some(f) => text(
                    serde_json::to_string(&f.slots[from.min(f.slots.len())..])
                        .expect("plain data serialises"),
                    "application/json",
                    200,
                ),
                None => text(format!("no flight {i}\n"), "text/plain", 404),
            }
        }
        "/api/frame" => {
            let st = shared.lock();
            let k = query(&url, "k").unwrap_or(0);
            text(draw::frame(&st.flights, k).to_svg(), "image/svg+xml", 200)
        }
        "/api/events" => {
            // written by hand on the raw stream, flushed event by event:
            // tiny_http's chunked encoder holds 8 KiB before it sends
            let mut events = Events {
                shared: shared.clone(),
                sent: Vec::new(),
                ended: false,
            };
            shared.lock().streams += 1;
            let mut w = req.into_writer();
            let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\n\
                        Cache-Control: no-store\r\nConnection: close\r\n\r\n";
            if w.write_all(head.as_bytes())
                .and_then(|()| w.flush())
                .is_err()
            {
                shared.lock().streams -= 1;
                return;
            }
            while let Some(chunk) = events.next_chunk() {
                if w.write_all(&chunk).and_then(|()| w.flush()).is_err() {
                    break; // the page went away
                }
                if events.ended {
                    break; // `done` is on the wire
                }
            }
            // only now may a finishing flight's process exit
            shared.lock().streams -= 1;
            shared.changed.notify_all();
            return;
        }
        _ => text("not found\n".into(), "text/plain", 404),
    };
    let _ = req.respond(reply);
}

/// Serves `shared` on `addr` (`127.0.0.1:8080`, say) from a thread of its
/// own; each request gets a thread.
pub fn serve(addr: &str, shared: Arc<Shared>) -> Result<Server, ViewError> {
    let server = tiny_http::Server::http(addr).map_err(|e| ViewError::Server {
        addr: addr.to_owned(),
        message: e.to_string(),
    })?;
    let bound = server
        .server_addr()
        .to_ip()
        .ok_or_else(|| ViewError::Server {
            addr: addr.to_owned(),
            message: "not an IP address".into(),
        })?;
    let server = Arc::new(server);
    let s = server.clone();
    let thread = std::thread::spawn(move || {
        for req in s.incoming_requests() {
            let shared = shared.clone();
            std::thread::spawn(move || respond(req, &shared));
        }
    });
    Ok(Server {
        server,
        addr: bound,
        thread: Some(thread),
    })
}

//! A loopback HTTP server for the live-client tests (a real server on 127.0.0.1, not a
//! mocked client), bounded in requests and stopped when dropped.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A request as the server saw it: its body and its Authorization header.
pub type Received = (String, Option<String>);

/// A loopback server answering each request with `reply(n, body)` → (status, body, delay).
pub struct Server {
    pub url: String,
    pub hits: Arc<AtomicUsize>,
    /// The most requests the server held at once (read to answer, not yet answered).
    pub peak: Arc<AtomicUsize>,
    /// Each request's body and Authorization header, in arrival order.
    pub bodies: Arc<Mutex<Vec<Received>>>,
    /// Each request's peer address (the client's end of its connection), in arrival order.
    pub peers: Arc<Mutex<Vec<Option<std::net::SocketAddr>>>>,
    server: Arc<tiny_http::Server>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Server {
    pub fn start(reply: impl Fn(usize, &str) -> (u16, String, u64) + Send + Sync + 'static) -> Server {
        Server::start_with_auth(move |n, body, _| reply(n, body))
    }

    /// As [`Server::start`], the reply also seeing the request's Authorization header.
    pub fn start_with_auth(reply: impl Fn(usize, &str, Option<&str>) -> (u16, String, u64) + Send + Sync + 'static) -> Server {
        Server::start_with_headers(move |n, body, auth| {
            let (status, text, delay) = reply(n, body, auth);
            (status, text, delay, Vec::new())
        })
    }

    /// As [`Server::start_with_auth`], the reply also naming response headers.
    pub fn start_with_headers(
        reply: impl Fn(usize, &str, Option<&str>) -> (u16, String, u64, Vec<(&'static str, String)>) + Send + Sync + 'static,
    ) -> Server {
        Server::start_pool(1, reply)
    }

    /// As [`Server::start`] with `handlers` threads answering at once (a server with no
    /// batch limit up to `handlers`); `peak` tells the most requests it held at once.
    pub fn start_concurrent(handlers: usize, reply: impl Fn(usize, &str) -> (u16, String, u64) + Send + Sync + 'static) -> Server {
        Server::start_pool(handlers, move |n, body, _| {
            let (status, text, delay) = reply(n, body);
            (status, text, delay, Vec::new())
        })
    }

    fn start_pool(
        handlers: usize,
        reply: impl Fn(usize, &str, Option<&str>) -> (u16, String, u64, Vec<(&'static str, String)>) + Send + Sync + 'static,
    ) -> Server {
        let server = Arc::new(tiny_http::Server::http("127.0.0.1:0").unwrap());
        let port = server.server_addr().to_ip().unwrap().port();
        let hits = Arc::new(AtomicUsize::new(0));
        let (now, peak) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
        let bodies = Arc::new(Mutex::new(Vec::new()));
        let peers = Arc::new(Mutex::new(Vec::new()));
        let reply = Arc::new(reply);
        let threads = (0..handlers.max(1))
            .map(|_| {
                let (s, h, b, reply, now, peak) = (server.clone(), hits.clone(), bodies.clone(), reply.clone(), now.clone(), peak.clone());
                let p = peers.clone();
                std::thread::spawn(move || {
                    // Bounded: the test server stops by itself after 2000 requests or when
                    // unblocked.
                    while h.load(Ordering::SeqCst) < 2000 {
                        let Ok(mut req) = s.recv() else { break };
                        let held = now.fetch_add(1, Ordering::SeqCst) + 1;
                        peak.fetch_max(held, Ordering::SeqCst);
                        let n = h.fetch_add(1, Ordering::SeqCst);
                        let mut body = String::new();
                        let _ = req.as_reader().read_to_string(&mut body);
                        let auth = req.headers().iter().find(|x| x.field.equiv("Authorization")).map(|x| x.value.to_string());
                        b.lock().unwrap().push((body.clone(), auth.clone()));
                        p.lock().unwrap().push(req.remote_addr().copied());
                        let (status, text, delay, headers) = reply(n, &body, auth.as_deref());
                        if delay > 0 {
                            std::thread::sleep(Duration::from_millis(delay));
                        }
                        let mut resp = tiny_http::Response::from_string(text)
                            .with_status_code(status)
                            .with_header("Content-Type: application/json".parse::<tiny_http::Header>().unwrap());
                        for (name, value) in headers {
                            resp.add_header(tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()).unwrap());
                        }
                        now.fetch_sub(1, Ordering::SeqCst);
                        let _ = req.respond(resp);
                    }
                })
            })
            .collect();
        Server { url: format!("http://127.0.0.1:{port}/v1"), hits, peak, bodies, peers, server, threads }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        for _ in &self.threads {
            self.server.unblock();
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

//! A loopback HTTP server for the live-client tests (a real server on 127.0.0.1, not a
//! mocked client), bounded in requests and stopped when dropped.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A loopback server answering each request with `reply(n, body)` → (status, body, delay).
pub struct Server {
    pub url: String,
    pub hits: Arc<AtomicUsize>,
    /// Each request's body and Authorization header, in arrival order.
    pub bodies: Arc<Mutex<Vec<(String, Option<String>)>>>,
    server: Arc<tiny_http::Server>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    pub fn start(reply: impl Fn(usize, &str) -> (u16, String, u64) + Send + 'static) -> Server {
        Server::start_with_auth(move |n, body, _| reply(n, body))
    }

    /// As [`Server::start`], the reply also seeing the request's Authorization header.
    pub fn start_with_auth(reply: impl Fn(usize, &str, Option<&str>) -> (u16, String, u64) + Send + 'static) -> Server {
        Server::start_with_headers(move |n, body, auth| {
            let (status, text, delay) = reply(n, body, auth);
            (status, text, delay, Vec::new())
        })
    }

    /// As [`Server::start_with_auth`], the reply also naming response headers.
    pub fn start_with_headers(
        reply: impl Fn(usize, &str, Option<&str>) -> (u16, String, u64, Vec<(&'static str, String)>) + Send + 'static,
    ) -> Server {
        let server = Arc::new(tiny_http::Server::http("127.0.0.1:0").unwrap());
        let port = server.server_addr().to_ip().unwrap().port();
        let hits = Arc::new(AtomicUsize::new(0));
        let bodies = Arc::new(Mutex::new(Vec::new()));
        let (s, h, b) = (server.clone(), hits.clone(), bodies.clone());
        let thread = std::thread::spawn(move || {
            // Bounded: the test server stops by itself after 2000 requests or when unblocked.
            for _ in 0..2000 {
                let Ok(mut req) = s.recv() else { break };
                let n = h.fetch_add(1, Ordering::SeqCst);
                let mut body = String::new();
                let _ = req.as_reader().read_to_string(&mut body);
                let auth = req.headers().iter().find(|x| x.field.equiv("Authorization")).map(|x| x.value.to_string());
                b.lock().unwrap().push((body.clone(), auth.clone()));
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
                let _ = req.respond(resp);
            }
        });
        Server { url: format!("http://127.0.0.1:{port}/v1"), hits, bodies, server, thread: Some(thread) }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

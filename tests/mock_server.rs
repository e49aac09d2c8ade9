//! A small scripted HTTP/1.1 server on 127.0.0.1 for the LLM client tests and benches: one
//! thread per connection, keep-alive, and per request a [`Behaviour`] chosen by the test
//! (a reply, garbage, empty choices, an error status with `Retry-After`, a stall, a dropped
//! connection). It stops when dropped.

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// What the server does with one request.
#[derive(Clone, Debug)]
pub enum Behaviour {
    /// 200 with a chat completion whose content is this text.
    Reply(String),
    /// 200 with a body that is not JSON.
    Garbage,
    /// 200 with `"choices": []`.
    EmptyChoices,
    /// This status, with `Retry-After` when given.
    Status(u16, Option<String>),
    /// Wait this long, then reply with the text.
    Stall(Duration, String),
    /// Read the request, then close the connection without a response.
    Drop,
}

/// One request as the server saw it.
#[derive(Clone, Debug)]
pub struct Seen {
    /// The request line and headers, lowercased names.
    pub headers: Vec<(String, String)>,
    /// The body.
    pub body: String,
}

type Handler = dyn Fn(usize, &Seen) -> Behaviour + Send + Sync;

/// The server.
pub struct MockServer {
    port: u16,
    hits: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    seen: Arc<Mutex<Vec<Seen>>>,
    accept: Option<JoinHandle<()>>,
}

impl MockServer {
    /// Starts a server whose `handler` gets the request index (from 0) and the request.
    pub fn start(handler: impl Fn(usize, &Seen) -> Behaviour + Send + Sync + 'static) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1");
        let port = listener.local_addr().unwrap().port();
        let hits = Arc::new(AtomicUsize::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let seen = Arc::new(Mutex::new(Vec::new()));
        let handler: Arc<Handler> = Arc::new(handler);
        let (h, s, v) = (hits.clone(), stop.clone(), seen.clone());
        let accept = std::thread::spawn(move || {
            for conn in listener.incoming() {
                if s.load(Ordering::SeqCst) {
                    break;
                }
                let Ok(conn) = conn else { continue };
                let (h, v, handler, s) = (h.clone(), v.clone(), handler.clone(), s.clone());
                std::thread::spawn(move || serve(conn, &h, &v, handler.as_ref(), &s));
            }
        });
        Self { port, hits, stop, seen, accept: Some(accept) }
    }

    /// A server that always behaves the same.
    pub fn always(b: Behaviour) -> Self {
        Self::start(move |_, _| b.clone())
    }

    /// `http://127.0.0.1:PORT/v1`.
    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}/v1", self.port)
    }

    /// Requests received so far.
    pub fn hits(&self) -> usize {
        self.hits.load(Ordering::SeqCst)
    }

    /// Every request received so far.
    pub fn seen(&self) -> Vec<Seen> {
        self.seen.lock().unwrap().clone()
    }
}

impl Drop for MockServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = TcpStream::connect(("127.0.0.1", self.port));
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

fn serve(conn: TcpStream, hits: &AtomicUsize, seen: &Mutex<Vec<Seen>>, handler: &Handler, stop: &AtomicBool) {
    let _ = conn.set_read_timeout(Some(Duration::from_secs(30)));
    let _ = conn.set_nodelay(true);
    let mut reader = BufReader::new(match conn.try_clone() {
        Ok(c) => c,
        Err(_) => return,
    });
    let mut out = conn;
    loop {
        let mut headers = Vec::new();
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap_or(0) == 0 || stop.load(Ordering::SeqCst) {
            return;
        }
        let mut length = 0usize;
        loop {
            let mut h = String::new();
            if reader.read_line(&mut h).unwrap_or(0) == 0 {
                return;
            }
            let h = h.trim_end();
            if h.is_empty() {
                break;
            }
            if let Some((k, v)) = h.split_once(':') {
                let (k, v) = (k.trim().to_ascii_lowercase(), v.trim().to_string());
                if k == "content-length" {
                    length = v.parse().unwrap_or(0);
                }
                headers.push((k, v));
            }
        }
        let mut body = vec![0u8; length];
        if reader.read_exact(&mut body).is_err() {
            return;
        }
        let req = Seen { headers, body: String::from_utf8_lossy(&body).into_owned() };
        let k = hits.fetch_add(1, Ordering::SeqCst);
        seen.lock().unwrap().push(req.clone());
        let (status, extra, body) = match handler(k, &req) {
            Behaviour::Reply(text) => (200, String::new(), completion(&text)),
            Behaviour::Stall(d, text) => {
                std::thread::sleep(d);
                (200, String::new(), completion(&text))
            }
            Behaviour::Garbage => (200, String::new(), "<html>502 bad gateway, or so</html>".to_string()),
            Behaviour::EmptyChoices => {
                (200, String::new(), r#"{"choices":[],"usage":{"prompt_tokens":1}}"#.to_string())
            }
            Behaviour::Status(s, retry) => {
                let extra = retry.map(|r| format!("retry-after: {r}\r\n")).unwrap_or_default();
                (s, extra, format!("{{\"error\":{{\"message\":\"status {s}\"}}}}"))
            }
            Behaviour::Drop => {
                let _ = out.shutdown(Shutdown::Both);
                return;
            }
        };
        // One write: a response split in two would meet Nagle and delayed ACKs (40 ms stalls).
        let response = format!(
            "HTTP/1.1 {status} X\r\ncontent-type: application/json\r\ncontent-length: {}\r\n{extra}\r\n{body}",
            body.len()
        );
        if out.write_all(response.as_bytes()).is_err() {
            return;
        }
    }
}

/// A chat-completion body with `text` as the content.
pub fn completion(text: &str) -> String {
    serde_json::json!({
        "id": "mock",
        "object": "chat.completion",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 100, "completion_tokens": 12, "total_tokens": 112}
    })
    .to_string()
}

/// The user message of a request body.
pub fn user_message(body: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(body).unwrap_or_default();
    v["messages"]
        .as_array()
        .and_then(|m| m.last())
        .and_then(|m| m["content"].as_str())
        .unwrap_or("")
        .to_string()
}

/// A well-behaved "LLM": answers each prompt in the shape it asks for, with the first active
/// target it lists (or the first candidate point), after a line of "thought".
pub fn smart_answer(body: &str) -> String {
    let user = user_message(body);
    let point = user
        .lines()
        .find_map(|l| l.strip_prefix("- ").and_then(|l| l.split(':').next()).filter(|p| p.starts_with('[')))
        .unwrap_or("[0, 0]")
        .to_string();
    if user.contains("central planner") {
        let n = user.lines().filter(|l| l.starts_with("- UAV ")).count();
        return (0..n).map(|k| format!("UAV {k}: {point}")).collect::<Vec<_>>().join("\n");
    }
    let thought = "Let me think: the urgent target is safe enough.\n";
    if user.contains("I recommend going to target [x, y]") {
        format!("{thought}I recommend going to target {point}")
    } else if user.contains("My role is <role>") {
        format!("{thought}My role is Coordinator. My priority is urgency, next target point is {point}")
    } else {
        format!("{thought}My priority is urgency, next target point is {point}")
    }
}

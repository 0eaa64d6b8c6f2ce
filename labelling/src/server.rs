//! `wsc label`: the labelling page and its JSON API, served on loopback behind a token.
//!
//! | request | what |
//! |---|---|
//! | `GET /?token=T` | the page |
//! | `GET /api/state?labeller=NAME` | the person's current question (issued if none is), progress, counts, agreement |
//! | `POST /api/answer` `{"labeller", "question", "answer"}` | stores the answer to the question issued to that person, then the new state |
//! | `POST /api/undo` `{"labeller"}` | retracts that person's latest answer, then the new state (the question comes back) |
//! | `GET /images/I.png?token=T` | image I, 48 x 48 (the page scales it up with nearest-neighbour) |
//!
//! Every API request carries the token in an `X-Wsc-Token` header (images in the query, since an
//! `<img>` cannot send headers). An answer is accepted only for the question the server issued to that
//! person and still waits for; anything else is refused with 409 and changes nothing. The journal is
//! synced before the reply, so an answer the page shows as stored survives a crash.

use std::collections::HashMap;
use std::io::{Cursor, Read};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rand::RngCore;
use serde::{Deserialize, Serialize};
use tiny_http::{Header, Method, Request, Response};

use crate::answer::Answer;
use crate::journal::{self, AnswerRecord, Journal};
use crate::label_set::LabelSet;
use crate::schedule::{Agreement, Question, Schedule};
use crate::LabellingError;

/// The page: HTML, CSS and JavaScript in one file, no build step.
const PAGE: &str = include_str!("../page/index.html");
/// Largest request body read; an answer is well under 200 bytes.
const MAX_BODY: u64 = 4096;
/// Header that carries the token.
pub const TOKEN_HEADER: &str = "X-Wsc-Token";
/// Longest labeller name.
const MAX_NAME: usize = 40;

#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Dataset folder holding `train.npz` (from `wsc import`); the journal is written beside it.
    pub data: PathBuf,
    pub listen: SocketAddr,
    /// Answers wanted, all people together.
    pub target: u64,
    /// Every this many pairs one is shown to everyone, for the agreement figure.
    pub share_every: u64,
    /// The token; a random one when `None`.
    pub token: Option<String>,
}

/// A question issued to a person and not yet answered.
#[derive(Debug, Clone, Copy)]
struct Issued {
    id: u64,
    question: Question,
}

struct State {
    set: LabelSet,
    /// `set.id()`, hashed once: it covers every image.
    dataset_id: String,
    journal: Journal,
    schedule: Schedule,
    issued: HashMap<String, Issued>,
    next_issue: u64,
    target: u64,
    pngs: Vec<Vec<u8>>,
}

pub struct LabelServer {
    http: tiny_http::Server,
    token: String,
    state: State,
}

#[derive(Debug, Serialize)]
struct QuestionView {
    id: u64,
    left: usize,
    right: usize,
    left_file: String,
    right_file: String,
    factor: usize,
    factor_name: String,
    text: String,
}

#[derive(Debug, Serialize)]
struct FactorCounts {
    name: String,
    left: u64,
    right: u64,
    same: u64,
    cant_tell: u64,
}

#[derive(Debug, Serialize)]
struct StateView {
    dataset: String,
    labeller: String,
    question: Option<QuestionView>,
    answered_by_you: u64,
    answered: u64,
    target: u64,
    factors: Vec<FactorCounts>,
    agreement: Agreement,
    your_agreement: Agreement,
}

#[derive(Debug, Deserialize)]
struct AnswerRequest {
    labeller: String,
    question: u64,
    answer: Answer,
}

#[derive(Debug, Deserialize)]
struct UndoRequest {
    labeller: String,
}

/// A refused or failed request: its status and what to tell the page.
struct Refusal(u16, String);

/// A [`LabelServer`] serving on its own thread; stopping or dropping it ends the server.
pub struct Serving {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// The page's address, token included.
    pub url: String,
    /// `http://HOST:PORT`, for API calls.
    pub base: String,
    pub token: String,
}

impl Serving {
    /// Stops the server and waits for its thread; `false` if it had panicked.
    pub fn stop(mut self) -> bool {
        self.end()
    }

    fn end(&mut self) -> bool {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().is_none_or(|t| t.join().is_ok())
    }
}

impl Drop for Serving {
    fn drop(&mut self) {
        self.end();
    }
}

impl LabelServer {
    pub fn open(config: &ServerConfig) -> Result<Self, LabellingError> {
        if config.target == 0 || config.share_every == 0 {
            return Err(LabellingError::Input(
                "--target and --share-every must be at least 1".into(),
            ));
        }
        let set = LabelSet::read(&config.data.join("train.npz"))?;
        let names: Vec<String> = set.factors.iter().map(|f| f.name.clone()).collect();
        let id = set.id();
        let journal_path = config.data.join(journal::FILE_NAME);
        let journal = Journal::open(&journal_path, &id, &names)?;
        let seed = u64::from_str_radix(&id, 16).unwrap_or(0);
        let mut schedule = Schedule::new(set.image_count(), names.len(), seed, config.share_every);
        for record in journal.standing() {
            schedule
                .apply(record)
                .map_err(|reason| LabellingError::Journal {
                    path: journal_path.clone(),
                    reason,
                })?;
        }
        let pngs = (0..set.image_count())
            .map(|i| encode_png(set.image(i)))
            .collect::<Result<Vec<_>, _>>()?;
        let http = tiny_http::Server::http(config.listen).map_err(|e| LabellingError::Server {
            address: config.listen.to_string(),
            reason: e.to_string(),
        })?;
        let token = config.token.clone().unwrap_or_else(random_token);
        tracing::info!(
            dataset = %config.data.display(),
            images = set.image_count(),
            answers = schedule.answered(),
            "labelling server ready"
        );
        Ok(Self {
            http,
            token,
            state: State {
                set,
                dataset_id: id,
                journal,
                schedule,
                issued: HashMap::new(),
                next_issue: 0,
                target: config.target,
                pngs,
            },
        })
    }

    pub fn address(&self) -> SocketAddr {
        self.http
            .server_addr()
            .to_ip()
            .expect("the server listens on TCP")
    }

    pub fn token(&self) -> &str {
        &self.token
    }

    /// The address to open in a browser, token included.
    pub fn url(&self) -> String {
        let address = self.address();
        let host = if address.ip().is_unspecified() {
            "127.0.0.1".to_string()
        } else {
            address.ip().to_string()
        };
        format!("http://{host}:{}/?token={}", address.port(), self.token)
    }

    pub fn journal_path(&self) -> &Path {
        self.state.journal.path()
    }

    /// Serves on a thread of its own until the returned handle is stopped or dropped (tests, the
    /// examples, anything that drives the page itself).
    pub fn spawn(self) -> Serving {
        let url = self.url();
        let base = format!("http://{}", self.address());
        let token = self.token.clone();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || self.run(&flag));
        Serving {
            stop,
            thread: Some(thread),
            url,
            base,
            token,
        }
    }

    /// Serves until `stop` is set.
    pub fn run(mut self, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            match self.http.recv_timeout(Duration::from_millis(200)) {
                Ok(Some(request)) => self.handle(request),
                Ok(None) => {}
                Err(e) => tracing::warn!("labelling server: {e}"),
            }
        }
    }

    fn handle(&mut self, mut request: Request) {
        let url = request.url().to_string();
        let (path, query) = url.split_once('?').unwrap_or((url.as_str(), ""));
        let query = parse_query(query);
        let header_token = request
            .headers()
            .iter()
            .find(|h| h.field.equiv(TOKEN_HEADER))
            .map(|h| h.value.as_str().to_string());
        let token = header_token.or_else(|| query.get("token").cloned());
        let authorised = token.is_some_and(|t| same_token(&t, &self.token));
        let method = request.method().clone();
        let response = if !authorised {
            Err(Refusal(
                403,
                "this page needs the token wsc label printed: open the address it showed".into(),
            ))
        } else {
            match (&method, path) {
                (Method::Get, "/") | (Method::Get, "/index.html") => {
                    let response = Response::from_string(PAGE)
                        .with_header(header("Content-Type", "text/html; charset=utf-8"));
                    respond(request, response);
                    return;
                }
                (Method::Get, p) if p.starts_with("/images/") => {
                    match p["/images/".len()..]
                        .strip_suffix(".png")
                        .and_then(|i| i.parse::<usize>().ok())
                        .and_then(|i| self.state.pngs.get(i))
                    {
                        Some(png) => {
                            let response = Response::from_data(png.clone())
                                .with_header(header("Content-Type", "image/png"))
                                .with_header(header("Cache-Control", "private, max-age=3600"));
                            respond(request, response);
                            return;
                        }
                        None => Err(Refusal(404, format!("no image {p}"))),
                    }
                }
                (Method::Get, "/api/state") => query
                    .get("labeller")
                    .ok_or_else(|| Refusal(400, "labeller is missing".into()))
                    .and_then(|l| check_name(l))
                    .and_then(|l| self.state.view(&l)),
                (Method::Post, "/api/answer") => {
                    read_json::<AnswerRequest>(&mut request).and_then(|a| self.state.answer(a))
                }
                (Method::Post, "/api/undo") => read_json::<UndoRequest>(&mut request)
                    .and_then(|u| self.state.undo(&u.labeller)),
                _ => Err(Refusal(404, format!("no such page: {method} {path}"))),
            }
        };
        let response = match response {
            Ok(view) => json_response(200, &view),
            Err(Refusal(status, error)) => {
                tracing::debug!(status, "refused {method} {path}: {error}");
                json_response(status, &serde_json::json!({ "error": error }))
            }
        };
        respond(request, response);
    }
}

impl State {
    fn view(&mut self, labeller: &str) -> Result<StateView, Refusal> {
        let question = match self.issued.get(labeller) {
            Some(issued) => Some(*issued),
            None => self.schedule.next_question(labeller).map(|question| {
                let issued = Issued {
                    id: self.next_issue,
                    question,
                };
                self.next_issue += 1;
                self.issued.insert(labeller.into(), issued);
                issued
            }),
        };
        let question = question.map(|Issued { id, question: q }| {
            let factor = &self.set.factors[q.factor];
            QuestionView {
                id,
                left: q.pair[0],
                right: q.pair[1],
                left_file: self.set.source_files[q.pair[0]].clone(),
                right_file: self.set.source_files[q.pair[1]].clone(),
                factor: q.factor,
                factor_name: factor.name.clone(),
                text: format!("In which image is {}?", factor.question),
            }
        });
        let (agreement, your_agreement) = self.schedule.agreement(labeller);
        Ok(StateView {
            dataset: self.dataset_id.clone(),
            labeller: labeller.into(),
            question,
            answered_by_you: self.schedule.answered_by(labeller),
            answered: self.schedule.answered(),
            target: self.target,
            factors: self
                .set
                .factors
                .iter()
                .zip(self.schedule.counts_per_factor())
                .map(|(f, [left, right, same, cant_tell])| FactorCounts {
                    name: f.name.clone(),
                    left,
                    right,
                    same,
                    cant_tell,
                })
                .collect(),
            agreement,
            your_agreement,
        })
    }

    fn answer(&mut self, request: AnswerRequest) -> Result<StateView, Refusal> {
        let labeller = check_name(&request.labeller)?;
        let Some(issued) = self.issued.get(&labeller).copied() else {
            return Err(Refusal(
                409,
                format!("no question is waiting for {labeller}: reload the page"),
            ));
        };
        if issued.id != request.question {
            return Err(Refusal(
                409,
                format!(
                    "question {} was not asked of {labeller} (the question waiting is {}): nothing stored",
                    request.question, issued.id
                ),
            ));
        }
        let record = AnswerRecord {
            id: self.journal.next_id(),
            labeller: labeller.clone(),
            pair_index: issued.question.pair_index,
            pair: issued.question.pair,
            factor: issued.question.factor,
            answer: request.answer,
            at_ms: now_ms(),
        };
        self.journal.record_answer(record.clone()).map_err(|e| {
            tracing::error!("could not store an answer: {e}");
            Refusal(
                500,
                format!("the answer could not be stored ({e}); try again"),
            )
        })?;
        self.schedule
            .apply(&record)
            .map_err(|e| Refusal(500, format!("internal: {e}")))?;
        self.issued.remove(&labeller);
        self.view(&labeller)
    }

    fn undo(&mut self, labeller: &str) -> Result<StateView, Refusal> {
        let labeller = check_name(labeller)?;
        let undone = self.journal.undo_last(&labeller, now_ms()).map_err(|e| {
            tracing::error!("could not store an undo: {e}");
            Refusal(
                500,
                format!("the undo could not be stored ({e}); try again"),
            )
        })?;
        match undone {
            Some(record) => {
                self.schedule.retract(&record);
                // The retracted question is the next one asked.
                self.issued.remove(&labeller);
                self.view(&labeller)
            }
            None => Err(Refusal(409, format!("{labeller} has no answer to undo"))),
        }
    }
}

fn check_name(name: &str) -> Result<String, Refusal> {
    let ok = !name.is_empty()
        && name.chars().count() <= MAX_NAME
        && name
            .chars()
            .all(|c| c.is_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(name.to_string())
    } else {
        Err(Refusal(
            400,
            format!("a labeller name is 1 to {MAX_NAME} letters, digits, '_', '-' or '.'"),
        ))
    }
}

fn read_json<T: for<'de> Deserialize<'de>>(request: &mut Request) -> Result<T, Refusal> {
    if request.body_length().is_some_and(|n| n as u64 > MAX_BODY) {
        return Err(Refusal(413, "request body too large".into()));
    }
    let mut body = Vec::new();
    request
        .as_reader()
        .take(MAX_BODY + 1)
        .read_to_end(&mut body)
        .map_err(|e| Refusal(400, format!("reading the request: {e}")))?;
    if body.len() as u64 > MAX_BODY {
        return Err(Refusal(413, "request body too large".into()));
    }
    serde_json::from_slice(&body).map_err(|e| Refusal(400, format!("bad request: {e}")))
}

fn json_response<T: Serialize>(status: u16, value: &T) -> Response<Cursor<Vec<u8>>> {
    let body = serde_json::to_vec(value).unwrap_or_else(|_| b"{}".to_vec());
    Response::from_data(body)
        .with_status_code(status)
        .with_header(header("Content-Type", "application/json"))
        .with_header(header("Cache-Control", "no-store"))
}

fn respond<R: Read>(request: Request, response: Response<R>) {
    let response = response
        .with_header(header("X-Content-Type-Options", "nosniff"))
        .with_header(header("X-Frame-Options", "DENY"));
    if let Err(e) = request.respond(response) {
        tracing::debug!("the browser went away before the reply: {e}");
    }
}

fn header(name: &str, value: &str) -> Header {
    Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("valid header")
}

fn parse_query(query: &str) -> HashMap<String, String> {
    query
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (percent_decode(k), percent_decode(v)))
        .collect()
}

fn percent_decode(s: &str) -> String {
    let hex = |b: u8| (b as char).to_digit(16).map(|d| d as u8);
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let escaped = (bytes[i] == b'%' && i + 2 < bytes.len())
            .then(|| Some(hex(bytes[i + 1])? * 16 + hex(bytes[i + 2])?))
            .flatten();
        match (escaped, bytes[i]) {
            (Some(b), _) => {
                out.push(b);
                i += 3;
                continue;
            }
            (None, b'+') => out.push(b' '),
            (None, b) => out.push(b),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Compares without stopping at the first difference, so response times do not reveal a prefix.
fn same_token(given: &str, expected: &str) -> bool {
    given.len() == expected.len()
        && given
            .bytes()
            .zip(expected.bytes())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b))
            == 0
}

fn random_token() -> String {
    let mut bytes = [0u8; 16];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

fn encode_png(rgb: &[u8]) -> Result<Vec<u8>, LabellingError> {
    let size = wsc_envs::scene::IMAGE_SIZE as u32;
    let image = image::RgbImage::from_raw(size, size, rgb.to_vec())
        .ok_or_else(|| LabellingError::Input("an image has the wrong size".into()))?;
    let mut png = Cursor::new(Vec::new());
    image
        .write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| LabellingError::Input(format!("encoding an image: {e}")))?;
    Ok(png.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queries_decode_and_tokens_compare_exactly() {
        let q = parse_query("labeller=ann%20b&token=ab%2Fc&x");
        assert_eq!(q["labeller"], "ann b");
        assert_eq!(q["token"], "ab/c");
        assert!(same_token("abc", "abc"));
        assert!(!same_token("abd", "abc") && !same_token("ab", "abc"));
        assert_eq!(random_token().len(), 32);
        assert!(check_name("ann-1").is_ok());
        assert!(
            check_name("").is_err() && check_name("a b").is_err() && check_name("<x>").is_err()
        );
    }
}

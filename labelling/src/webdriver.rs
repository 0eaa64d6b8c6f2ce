//! A small W3C WebDriver client, enough to drive the labelling page in headless Chromium through
//! `chromedriver` (Debian's `chromium` and `chromium-driver`): open a page, run a script, press keys,
//! type, take a screenshot.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::LabellingError;

/// WebDriver's key codes for the keys the page uses.
pub mod keys {
    pub const LEFT: &str = "\u{E012}";
    pub const RIGHT: &str = "\u{E014}";
    pub const DOWN: &str = "\u{E015}";
    pub const SPACE: &str = " ";
    pub const BACKSPACE: &str = "\u{E003}";
    pub const ENTER: &str = "\u{E007}";
}

/// The W3C name of an element reference in a reply.
const ELEMENT_KEY: &str = "element-6066-11e4-a52e-4f735466cecf";

fn err(what: impl std::fmt::Display) -> LabellingError {
    LabellingError::WebDriver(what.to_string())
}

/// A headless Chromium session; the browser and its driver end when this is dropped.
pub struct Browser {
    driver: Child,
    /// The browser's profile and temporary files, removed on drop: Chromium leaves folders in the
    /// temporary directory on every start otherwise.
    scratch: PathBuf,
    base: String,
    session: String,
    agent: ureq::Agent,
}

/// Where a program is: `$VAR`, else the first of `names` on the PATH.
fn find_program(var: &str, names: &[&str]) -> Result<PathBuf, LabellingError> {
    if let Some(p) = std::env::var_os(var) {
        return Ok(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        for name in names {
            let candidate = dir.join(name);
            if candidate.is_file() {
                return Ok(candidate);
            }
        }
    }
    Err(err(format!(
        "none of {names:?} is on the PATH (set {var}); on Debian: apt-get install chromium \
         chromium-driver (deploy/setup does)"
    )))
}

impl Browser {
    /// Starts chromedriver on a free loopback port and a headless Chromium window of `width` x
    /// `height` pixels.
    pub fn start(width: u32, height: u32) -> Result<Self, LabellingError> {
        let driver_path = find_program("WSC_CHROMEDRIVER", &["chromedriver"])?;
        let chromium = find_program("WSC_CHROMIUM", &["chromium", "chromium-browser"])?;
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(err)?
            .port();
        let scratch =
            std::env::temp_dir().join(format!("wsc-chromium-{}-{port}", std::process::id()));
        std::fs::create_dir_all(&scratch).map_err(LabellingError::io(&scratch))?;
        let driver = Command::new(&driver_path)
            .arg(format!("--port={port}"))
            .env("TMPDIR", &scratch)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| err(format!("starting {}: {e}", driver_path.display())))?;
        let agent = ureq::AgentBuilder::new()
            .timeout(Duration::from_secs(60))
            .build();
        let base = format!("http://127.0.0.1:{port}");
        let mut browser = Self {
            driver,
            scratch,
            base,
            session: String::new(),
            agent,
        };
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let ready = browser
                .agent
                .get(&format!("{}/status", browser.base))
                .call()
                .ok()
                .and_then(|r| r.into_json::<Value>().ok())
                .is_some_and(|v| v["value"]["ready"] == json!(true));
            if ready {
                break;
            }
            if Instant::now() > deadline {
                return Err(err("chromedriver did not become ready within 20 s"));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let capabilities = json!({
            "capabilities": { "alwaysMatch": {
                "browserName": "chrome",
                "goog:chromeOptions": {
                    "binary": chromium,
                    // No background networking: this machine's closed network refuses those
                    // connections, and a test page needs none of them.
                    "args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                             "--disable-dev-shm-usage", "--no-first-run",
                             "--disable-background-networking", "--disable-component-update",
                             "--disable-sync",
                             format!("--user-data-dir={}", browser.scratch.join("profile").display()),
                             format!("--window-size={width},{height}")]
                }
            }}
        });
        let reply = browser.post("/session", capabilities)?;
        browser.session = reply["sessionId"]
            .as_str()
            .ok_or_else(|| err(format!("no session id in {reply}")))?
            .to_string();
        Ok(browser)
    }

    fn post(&self, path: &str, body: Value) -> Result<Value, LabellingError> {
        let url = format!("{}{path}", self.base);
        match self.agent.post(&url).send_json(body) {
            Ok(r) => Ok(r.into_json::<Value>().map_err(err)?["value"].take()),
            Err(ureq::Error::Status(code, r)) => {
                let text = r.into_string().unwrap_or_default();
                Err(err(format!("{path}: HTTP {code}: {text}")))
            }
            Err(e) => Err(err(format!("{path}: {e}"))),
        }
    }

    fn session_path(&self, tail: &str) -> String {
        format!("/session/{}{tail}", self.session)
    }

    pub fn goto(&self, url: &str) -> Result<(), LabellingError> {
        self.post(&self.session_path("/url"), json!({ "url": url }))
            .map(|_| ())
    }

    /// Runs `script` (a function body; `arguments` holds `args`) and returns what it returns.
    pub fn execute(&self, script: &str, args: Value) -> Result<Value, LabellingError> {
        self.post(
            &self.session_path("/execute/sync"),
            json!({ "script": script, "args": args }),
        )
    }

    /// Presses and releases one key, as a person at the keyboard does.
    pub fn press(&self, key: &str) -> Result<(), LabellingError> {
        let actions = json!({ "actions": [{
            "type": "key", "id": "keyboard",
            "actions": [{ "type": "keyDown", "value": key }, { "type": "keyUp", "value": key }]
        }]});
        self.post(&self.session_path("/actions"), actions)
            .map(|_| ())
    }

    /// Types `text` into the element `css` selects.
    pub fn type_into(&self, css: &str, text: &str) -> Result<(), LabellingError> {
        let found = self.post(
            &self.session_path("/element"),
            json!({ "using": "css selector", "value": css }),
        )?;
        let id = found[ELEMENT_KEY]
            .as_str()
            .ok_or_else(|| err(format!("no element {css}: {found}")))?;
        self.post(
            &self.session_path(&format!("/element/{id}/value")),
            json!({ "text": text }),
        )
        .map(|_| ())
    }

    /// Polls `script` every few milliseconds until it returns something other than null or false.
    pub fn wait_for(&self, script: &str, timeout: Duration) -> Result<Value, LabellingError> {
        let deadline = Instant::now() + timeout;
        loop {
            let v = self.execute(script, json!([]))?;
            if !(v.is_null() || v == json!(false)) {
                return Ok(v);
            }
            if Instant::now() > deadline {
                return Err(err(format!("waited {timeout:?} for the page: {script}")));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Saves a PNG of the window.
    pub fn screenshot(&self, path: &Path) -> Result<(), LabellingError> {
        let url = format!("{}{}", self.base, self.session_path("/screenshot"));
        let reply: Value = self
            .agent
            .get(&url)
            .call()
            .map_err(err)?
            .into_json()
            .map_err(err)?;
        let png = decode_base64(reply["value"].as_str().unwrap_or_default())
            .ok_or_else(|| err("the screenshot is not base64"))?;
        std::fs::write(path, png).map_err(LabellingError::io(path))
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let url = format!("{}{}", self.base, self.session_path(""));
            let _ = self.agent.delete(&url).call();
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
        let _ = std::fs::remove_dir_all(&self.scratch);
    }
}

fn decode_base64(text: &str) -> Option<Vec<u8>> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let digits: Vec<u8> = text
        .bytes()
        .filter(|c| !c.is_ascii_whitespace() && *c != b'=')
        .map(value)
        .collect::<Option<_>>()?;
    let mut out = Vec::with_capacity(digits.len() * 3 / 4);
    for chunk in digits.chunks(4) {
        let n = chunk
            .iter()
            .enumerate()
            .fold(0u32, |acc, (i, &d)| acc | (u32::from(d) << (18 - 6 * i)));
        let bytes = n.to_be_bytes();
        out.extend_from_slice(&bytes[1..chunk.len()]);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_decodes_with_and_without_padding() {
        assert_eq!(super::decode_base64("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(super::decode_base64("aGVsbG8h").unwrap(), b"hello!");
        assert_eq!(super::decode_base64("aGk=").unwrap(), b"hi");
        assert!(super::decode_base64("a$").is_none());
    }
}

//! A simulated person who labels through the page in a real browser: for each question on screen it
//! reads the true factor values of the two images (known to the simulator, by file name), answers
//! with the keyboard, and errs with a given probability. It records what it answered, so a test can
//! check that the exported labels are exactly that.

use std::collections::HashMap;
use std::time::Duration;

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

use crate::answer::Answer;
use crate::webdriver::{keys, Browser};
use crate::LabellingError;

/// How long one question may take to appear.
const QUESTION_TIMEOUT: Duration = Duration::from_secs(20);

/// What the simulated person answered to one question.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Given {
    pub pair: [usize; 2],
    pub factor: usize,
    pub answer: Answer,
}

#[derive(Debug, Clone)]
pub struct Behaviour {
    /// Probability of answering the wrong way round (an ordered answer flipped).
    pub error: f64,
    /// Probability of answering Same or Can't tell (half each) instead of an order.
    pub unsure: f64,
    /// Probability, after an answer, of pressing undo and answering that question again.
    pub undo: f64,
    pub seed: u64,
}

pub struct SimulatedPerson {
    pub name: String,
    /// Per source file name, the true factor values in the dataset's factor order.
    pub truth: HashMap<String, Vec<f32>>,
    pub behaviour: Behaviour,
}

impl SimulatedPerson {
    /// Opens `url` (the address `wsc label` prints), signs in by name if the page asks, and answers
    /// `count` questions. Returns the standing answers in the order given (undone ones removed).
    pub fn label(
        &self,
        browser: &Browser,
        url: &str,
        count: usize,
    ) -> Result<Vec<Given>, LabellingError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.behaviour.seed);
        browser.goto(url)?;
        let login = browser.wait_for(
            "const l = document.getElementById('login'); const q = document.getElementById('labelling');\
             return (!l.hidden) ? 'login' : (!q.hidden ? 'labelling' : null);",
            QUESTION_TIMEOUT,
        )?;
        if login == json!("login") {
            browser.type_into("#name", &self.name)?;
            browser.press(keys::ENTER)?;
        }
        let mut given: Vec<Given> = Vec::with_capacity(count);
        let mut last_id: Option<i64> = None;
        while given.len() < count {
            let shown = self.wait_for_question(browser, last_id)?;
            last_id = Some(shown.id);
            let answer = self.choose(&shown, &mut rng)?;
            browser.press(match answer {
                Answer::Left => keys::LEFT,
                Answer::Right => keys::RIGHT,
                Answer::Same => keys::DOWN,
                Answer::CantTell => keys::SPACE,
            })?;
            given.push(Given {
                pair: [shown.left, shown.right],
                factor: shown.factor,
                answer,
            });
            if rng.gen_bool(self.behaviour.undo) {
                // Wait for the answer to be stored, then take it back: the same question returns.
                let next = self.wait_for_question(browser, last_id)?;
                last_id = Some(next.id);
                browser.press(keys::BACKSPACE)?;
                given.pop();
            }
        }
        // The last answer is stored once the page shows the next question.
        self.wait_for_question(browser, last_id)?;
        Ok(given)
    }

    fn choose(&self, shown: &Shown, rng: &mut ChaCha8Rng) -> Result<Answer, LabellingError> {
        let value = |file: &str| {
            self.truth
                .get(file)
                .and_then(|f| f.get(shown.factor).copied())
                .ok_or_else(|| {
                    LabellingError::Input(format!(
                        "the simulated person knows no factor {} for {file}",
                        shown.factor
                    ))
                })
        };
        let (left, right) = (value(&shown.left_file)?, value(&shown.right_file)?);
        if rng.gen_bool(self.behaviour.unsure) {
            return Ok(if rng.gen_bool(0.5) {
                Answer::Same
            } else {
                Answer::CantTell
            });
        }
        // The right image has more of the factor exactly when y = 1[f(left) < f(right)] is 1.
        let correct = if left < right {
            Answer::Right
        } else {
            Answer::Left
        };
        Ok(match (rng.gen_bool(self.behaviour.error), correct) {
            (false, a) => a,
            (true, Answer::Right) => Answer::Left,
            (true, _) => Answer::Right,
        })
    }

    fn wait_for_question(
        &self,
        browser: &Browser,
        after: Option<i64>,
    ) -> Result<Shown, LabellingError> {
        let script = format!(
            "const q = document.getElementById('question').dataset; \
             if (q.ready !== '1' || q.id === undefined || Number(q.id) === {after}) return null; \
             return {{id: Number(q.id), left: Number(q.left), right: Number(q.right), \
                     factor: Number(q.factor), left_file: q.leftFile, right_file: q.rightFile}};",
            after = after.unwrap_or(-1)
        );
        let v = browser.wait_for(&script, QUESTION_TIMEOUT)?;
        Shown::from_json(&v).ok_or_else(|| {
            LabellingError::WebDriver(format!("unexpected question on the page: {v}"))
        })
    }
}

struct Shown {
    id: i64,
    left: usize,
    right: usize,
    factor: usize,
    left_file: String,
    right_file: String,
}

impl Shown {
    fn from_json(v: &Value) -> Option<Self> {
        Some(Self {
            id: v["id"].as_i64()?,
            left: v["left"].as_u64()? as usize,
            right: v["right"].as_u64()? as usize,
            factor: v["factor"].as_u64()? as usize,
            left_file: v["left_file"].as_str()?.to_string(),
            right_file: v["right_file"].as_str()?.to_string(),
        })
    }
}

/// Writes 48 x 48 RGB images (as in a dataset file) to `dir` as `img_00000.png`, ...: a simulator's
/// images as the files a person would import. Returns the file names in order.
pub fn write_pngs(images: &[u8], dir: &std::path::Path) -> Result<Vec<String>, LabellingError> {
    use crate::label_set::IMAGE_BYTES;
    std::fs::create_dir_all(dir).map_err(LabellingError::io(dir))?;
    let size = wsc_envs::scene::IMAGE_SIZE as u32;
    images
        .chunks_exact(IMAGE_BYTES)
        .enumerate()
        .map(|(i, rgb)| {
            let name = format!("img_{i:05}.png");
            let path = dir.join(&name);
            image::RgbImage::from_raw(size, size, rgb.to_vec())
                .expect("48 x 48 x 3 bytes")
                .save(&path)
                .map_err(|e| LabellingError::Input(format!("{}: {e}", path.display())))?;
            Ok(name)
        })
        .collect()
}

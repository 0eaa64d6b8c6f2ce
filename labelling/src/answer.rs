//! What a person can answer to "in which image is ...?".

use serde::{Deserialize, Serialize};

/// One answer about one factor of one pair, the left image being the pair's first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Answer {
    /// The left image has more of the factor ("further left", "more open", ...).
    Left,
    /// The right image has more of it.
    Right,
    /// Both have it equally.
    Same,
    CantTell,
}

impl Answer {
    pub const ALL: [Answer; 4] = [Answer::Left, Answer::Right, Answer::Same, Answer::CantTell];

    /// The rank label `y = 1[f(left) < f(right)]`, or `None` when the answer gives no order.
    pub fn rank_label(self) -> Option<u8> {
        match self {
            Answer::Left => Some(0),
            Answer::Right => Some(1),
            Answer::Same | Answer::CantTell => None,
        }
    }

    /// The code stored in the dataset's `answers` array (255 there: not asked).
    pub fn code(self) -> u8 {
        match self {
            Answer::Left => 0,
            Answer::Right => 1,
            Answer::Same => 2,
            Answer::CantTell => 3,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.code() == code)
    }
}

/// `answers` code of a factor a person was not asked about.
pub const NOT_ASKED: u8 = 255;

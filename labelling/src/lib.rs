//! Labels from people (DESIGN section 6, weak labels from a user's own images).
//!
//! * [`import`]: a folder of PNG or JPEG images becomes a dataset (48x48 RGB, the user's factors and
//!   questions, no true factor values).
//! * [`label_set`]: that dataset on disk: the arrays of the dataset format plus the questions, the
//!   source file names and, once exported, what each person answered.
//! * [`journal`]: every answer appended and synced as it is given, so a crash or a closed tab loses
//!   nothing; undo is a journal record too.
//! * [`schedule`]: which pair and question each person sees next, every image about equally often,
//!   some pairs shared between people so their agreement can be measured.
//! * [`server`]: the local web page (HTML and a little JavaScript, served by a Rust HTTP server) and
//!   its JSON API, behind a token.
//! * [`export`]: the journal into the dataset's pairs, labels and label mask.
//! * [`webdriver`] and [`simulated_person`]: a W3C WebDriver client and a simulated person who
//!   answers through the page in a real browser, for tests and experiments.

pub mod answer;
pub mod error;
pub mod export;
pub mod import;
pub mod journal;
pub mod label_set;
pub mod schedule;
pub mod server;
pub mod simulated_person;
pub mod webdriver;

pub use answer::Answer;
pub use error::LabellingError;

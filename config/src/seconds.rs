//! Durations in run files: written as seconds (`stats_every_s = 2.0`, integers accepted), held as
//! [`Duration`] once parsed, so that no service converts a float at each use. Negative, NaN and infinite
//! values are refused with the value in the message. Use with `#[serde(with = "wsc_config::seconds")]`.

use std::time::Duration;

use serde::{de::Error, Deserialize, Deserializer, Serializer};

pub fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(d.as_secs_f64())
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
    let seconds = f64::deserialize(d)?;
    Duration::try_from_secs_f64(seconds).map_err(|_| {
        D::Error::custom(format!(
            "{seconds} is not a duration in seconds (it must be finite and at least 0)"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Example {
        #[serde(with = "super")]
        every_s: Duration,
    }

    #[test]
    fn seconds_read_as_durations_and_write_back_the_same() {
        let e: Example = toml::from_str("every_s = 2.5").unwrap();
        assert_eq!(e.every_s, Duration::from_millis(2500));
        let e: Example = toml::from_str("every_s = 3").unwrap();
        assert_eq!(e.every_s, Duration::from_secs(3));
        assert_eq!(toml::to_string(&e).unwrap().trim(), "every_s = 3.0");
        let err = toml::from_str::<Example>("every_s = -1.0").unwrap_err();
        assert!(err.to_string().contains("-1 is not a duration"), "{err}");
        assert!(toml::from_str::<Example>("every_s = nan").is_err());
    }
}

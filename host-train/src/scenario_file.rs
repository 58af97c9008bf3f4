//! Scenarios as TOML files: load with defaults for missing keys, validate,
//! and print the effective scenario with every default spelled out.

use std::path::{Path, PathBuf};

use aerocharge_core::{Scenario, ScenarioError};

/// Why a scenario file was refused. Every message is one line naming the
/// file and, where known, the line or the field.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioFileError {
    /// The file could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The file is not valid TOML or does not match the scenario's fields.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the error (0 when unknown).
        line: usize,
        /// 1-based column (0 when unknown).
        column: usize,
        /// What the parser said.
        message: String,
    },
    /// The file parsed but a value is out of range.
    #[error("{path}: {error}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The first invalid field.
        error: ScenarioError,
    },
}

/// Reads and validates a scenario; `None` gives the defaults of `docs/model.md`.
pub fn load(path: Option<&Path>) -> Result<Scenario, ScenarioFileError> {
    let Some(path) = path else {
        return Ok(Scenario::default());
    };
    let text = std::fs::read_to_string(path).map_err(|error| ScenarioFileError::Io {
        path: path.to_owned(),
        error,
    })?;
    parse(&text, path)
}

/// Parses and validates scenario TOML; `path` only names the source in errors.
///
/// When `sensors` is given and `n_sensors` is not, `n_sensors` is taken
/// from the list, so a file may simply list its BLSs.
///
/// # Examples
///
/// ```
/// use std::path::Path;
/// use aerocharge_train::scenario_file::parse;
///
/// let s = parse("sensors = [[10, 20], [300, 40]]\nfairness = \"cumulative\"", Path::new("s.toml"))?;
/// assert_eq!(s.n_sensors, 2);
///
/// let err = parse("slot_s = -1", Path::new("s.toml")).unwrap_err();
/// assert_eq!(err.to_string(), "s.toml: scenario field `slot_s` = -1: allowed a finite number > 0");
/// # Ok::<(), aerocharge_train::scenario_file::ScenarioFileError>(())
/// ```
pub fn parse(text: &str, path: &Path) -> Result<Scenario, ScenarioFileError> {
    let parse_err = |e: toml::de::Error| {
        let at = e.span().map(|s| s.start).or_else(|| culprit_key(text));
        let (line, column) = at.map(|at| line_col(text, at)).unwrap_or((0, 0));
        ScenarioFileError::Parse {
            path: path.to_owned(),
            line,
            column,
            message: e.message().replace('\n', " ").trim().to_owned(),
        }
    };
    let mut table: toml::Table = toml::from_str(text).map_err(parse_err)?;
    let n_listed = match table.get("sensors") {
        Some(toml::Value::Array(list)) if !table.contains_key("n_sensors") => Some(list.len()),
        _ => None,
    };
    let scenario: Scenario = match n_listed {
        Some(n) => {
            table.insert("n_sensors".into(), toml::Value::Integer(n as i64));
            table.try_into().map_err(parse_err)?
        }
        // From the text itself, so that field errors keep their line numbers.
        None => toml::from_str(text).map_err(parse_err)?,
    };
    scenario
        .validate()
        .map_err(|error| ScenarioFileError::Invalid {
            path: path.to_owned(),
            error,
        })?;
    Ok(scenario)
}

/// Where the first top-level key that the scenario refuses on its own
/// starts in `text`, for errors the deserializer reports without a span
/// (an unknown field met through a table, an array of the wrong length).
fn culprit_key(text: &str) -> Option<usize> {
    use std::collections::BTreeMap;
    let keys: BTreeMap<toml::Spanned<String>, toml::Value> = toml::from_str(text).ok()?;
    let mut keys: Vec<_> = keys.into_iter().collect();
    keys.sort_by_key(|(k, _)| k.span().start);
    keys.into_iter().find_map(|(key, value)| {
        let alone = toml::Table::from_iter([(key.get_ref().clone(), value)]);
        alone
            .try_into::<Scenario>()
            .is_err()
            .then(|| key.span().start)
    })
}

/// 1-based line and column of byte offset `at` in `text`.
fn line_col(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// The scenario as TOML, every field included. `f32` values are printed at
/// their shortest round-trip form (`0.00625`, not `0.006250000093132257`).
pub fn to_toml(scenario: &Scenario) -> String {
    let mut value = toml::Value::try_from(scenario).expect("a scenario always serialises");
    tidy_floats(&mut value);
    let body = toml::to_string(&value).expect("a TOML value always prints");
    format!(
        "# AeroCharge scenario: every parameter of docs/model.md with its value in force.\n\
         # Units are in the key names (m, s, W, dBm, Hz, bit, bps).\n{body}"
    )
}

/// `scenario` with the BLS positions it flies spelled out: when `sensors` is
/// empty and the placement is static, the positions drawn from
/// `placement_seed`. The result gives bit-identical episodes (placement has
/// a random stream of its own), so its TOML is the effective scenario. A
/// placement redrawn every episode is left as it is.
pub fn with_drawn_sensors(scenario: &Scenario) -> Result<Scenario, ScenarioError> {
    let mut s = scenario.clone();
    if s.sensors.is_empty() && !s.redraw_sensors {
        let env = aerocharge_core::Env::new(scenario.clone())?;
        s.sensors = env
            .sensors()
            .iter()
            .copied()
            .collect::<heapless::Vec<_, { aerocharge_core::N_MAX }>>();
    }
    Ok(s)
}

fn tidy_floats(v: &mut toml::Value) {
    match v {
        toml::Value::Float(f) => {
            let short = (*f as f32).to_string();
            *f = short.parse().unwrap_or(*f);
        }
        toml::Value::Array(a) => a.iter_mut().for_each(tidy_floats),
        toml::Value::Table(t) => t.iter_mut().for_each(|(_, v)| tidy_floats(v)),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerocharge_core::{ChannelMode, TrafficMode};

    fn p() -> &'static Path {
        Path::new("s.toml")
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let text = to_toml(&Scenario::default());
        assert!(
            text.contains("eh_eta = [0.6, 0.00625, -0.0001875]"),
            "{text}"
        );
        assert!(text.contains("traffic = \"bernoulli\""));
        assert_eq!(parse(&text, p()).unwrap(), Scenario::default());
    }

    #[test]
    fn drawn_sensors_are_spelled_out_and_fly_the_same() {
        let s = Scenario::default();
        let drawn = with_drawn_sensors(&s).unwrap();
        assert_eq!(drawn.sensors.len(), 20);
        let printed = parse(&to_toml(&drawn), p()).unwrap();
        assert_eq!(printed, drawn);
        let (mut a, mut b) = (
            aerocharge_core::Env::new(s).unwrap(),
            aerocharge_core::Env::new(printed).unwrap(),
        );
        assert_eq!(a.sensors(), b.sensors());
        for seed in [0, 7] {
            a.reset(seed);
            b.reset(seed);
            while !a.is_done() {
                let u = [0.3, -0.7, 0.1];
                assert_eq!(a.step(u).unwrap(), b.step(u).unwrap());
            }
            assert_eq!(a.metrics(), b.metrics());
        }
        let redraw = Scenario {
            redraw_sensors: true,
            ..Scenario::default()
        };
        assert!(with_drawn_sensors(&redraw).unwrap().sensors.is_empty());
    }

    #[test]
    fn array_shape_errors_name_their_line() {
        let e = parse("slots = 10\nsensors = [[1, 2, 3]]\n", p()).unwrap_err();
        assert!(e.to_string().starts_with("s.toml:2:"), "{e}");
        let e = parse("a = 1\nsensors = [[1, 2]]\n", p()).unwrap_err();
        assert!(e.to_string().starts_with("s.toml:1:"), "{e}");
    }

    #[test]
    fn chained_reports_say_each_thing_once() {
        let e = parse("n_sensors = 100000\n", p()).unwrap_err();
        let chained = format!("{:#}", anyhow::Error::new(e));
        assert_eq!(
            chained,
            "s.toml: scenario field `n_sensors` = 100000: allowed [1, 64]"
        );
    }

    #[test]
    fn sensors_set_n() {
        let s = parse(
            "sensors = [[10, 20], [30.5, 40]]\ntraffic = \"full-buffer\"\nchannel = \"random\"",
            p(),
        )
        .unwrap();
        assert_eq!(s.n_sensors, 2);
        assert_eq!(s.sensors.as_slice(), &[[10.0, 20.0], [30.5, 40.0]]);
        assert_eq!(s.traffic, TrafficMode::FullBuffer);
        assert_eq!(s.channel, ChannelMode::Random);
    }

    #[test]
    fn errors_are_one_line_and_located() {
        let e = parse("slots = 10\nd_max_m = \"far\"\n", p()).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("s.toml:2:"), "{msg}");
        assert!(!msg.contains('\n'));
        let e = parse("slots = 10\nspeed_of_sound = 3\n", p()).unwrap_err();
        assert!(
            e.to_string().contains("unknown field `speed_of_sound`"),
            "{e}"
        );
        let e = parse("p_u_min_w = 20\n", p()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "s.toml: scenario field `p_u_max_w` = 10: allowed >= p_u_min_w (20)"
        );
        let e = parse("sensors = [[10, 500]]\n", p()).unwrap_err();
        assert!(e.to_string().contains("`sensors.y[0]` = 500"), "{e}");
        let e = parse("n_sensors = 3\nsensors = [[1, 1]]\n", p()).unwrap_err();
        assert!(
            e.to_string()
                .contains("`sensors` = 1: allowed equal to n_sensors (3)"),
            "{e}"
        );
        let e = parse("traffic = \"poisson\"\n", p()).unwrap_err();
        assert!(e.to_string().contains("s.toml:1:"), "{e}");
        assert!(load(Some(Path::new("/nonexistent/x.toml"))).is_err());
    }
}

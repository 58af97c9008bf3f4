//! Flown paths for [`crate::plot::Trajectories`]: one evaluation episode of
//! a policy, the SITL vehicle's `--out` report, or the bridge's `--log`.

use std::path::Path;

use aerocharge_core::{Env, Scenario};

use crate::evaluate::run_episode_with;
use crate::plot::Track;
use crate::policy::Policy;

/// Why a track could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The file could not be read or parsed.
    #[error("{path}: {message}")]
    File {
        /// File.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] aerocharge_core::ScenarioError),
    /// The policy's action was refused.
    #[error(transparent)]
    Env(#[from] aerocharge_core::EnvError),
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> TrackError {
    TrackError::File {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// Coverage radius of a BLS on the ground, `sqrt(D_max^2 - z^2)`, m (0 when
/// the UAV flies above `D_max`).
pub fn coverage_radius(s: &Scenario) -> f32 {
    (s.d_max_m * s.d_max_m - s.altitude_m * s.altitude_m)
        .max(0.0)
        .sqrt()
}

fn frame(s: &Scenario, env: &Env, title: &str) -> Track {
    Track {
        title: title.to_owned(),
        area_m: [s.area_width_m, s.area_height_m],
        sensors: env.sensors().to_vec(),
        radius_m: coverage_radius(s),
        path: Vec::new(),
        data: None,
    }
}

/// One episode of `policy` from seed `seed`: the start, each slot's
/// position, and whether any data arrived in it.
pub fn of_policy(
    s: &Scenario,
    policy: &mut dyn Policy,
    seed: u64,
    title: &str,
) -> Result<Track, TrackError> {
    let mut env = Env::new(s.clone())?;
    env.reset(seed);
    let start = env.position();
    let mut path = vec![start];
    let mut data = Vec::new();
    run_episode_with(&mut env, policy, seed, |e| {
        let slot = e.last_slot();
        path.push(slot.position_m);
        data.push(slot.data_total_bits > 0.0);
    })?;
    Ok(Track {
        path,
        data: Some(data),
        ..frame(s, &env, title)
    })
}

/// The BLS field of episode `seed` (it moves with the seed only where the
/// scenario redraws it).
fn field(s: &Scenario, seed: u64, title: &str) -> Result<Track, TrackError> {
    let mut env = Env::new(s.clone())?;
    env.reset(seed);
    let mut t = frame(s, &env, title);
    t.path.push(env.position());
    Ok(t)
}

/// The track of a SITL report (`aerocharge sitl --out FILE`): its
/// `track` rows (`x_m`, `y_m`, `data_bits`) over the field of its `seed`.
/// The path starts at the scenario's UAV start.
pub fn of_sitl_report(s: &Scenario, path: &Path, title: &str) -> Result<Track, TrackError> {
    #[derive(serde::Deserialize)]
    struct Slot {
        x_m: f32,
        y_m: f32,
        data_bits: f32,
    }
    #[derive(serde::Deserialize)]
    struct Report {
        seed: u64,
        track: Vec<Slot>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
    let r: Report = serde_json::from_str(&text).map_err(|e| file_err(path, e))?;
    let mut t = field(s, r.seed, title)?;
    t.path.extend(r.track.iter().map(|p| [p.x_m, p.y_m]));
    t.data = Some(r.track.iter().map(|p| p.data_bits > 0.0).collect());
    Ok(t)
}

/// The track of a bridge log (`aerocharge bridge --log FILE`): the
/// reported positions of its `slot` rows over the field of episode `seed`
/// (the bridge's `--seed`). A bridge log has no data column: no slot is
/// marked.
pub fn of_bridge_log(
    s: &Scenario,
    path: &Path,
    seed: u64,
    title: &str,
) -> Result<Track, TrackError> {
    let mut r = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .map_err(|e| file_err(path, e))?;
    let headers = r.headers().map_err(|e| file_err(path, e))?.clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| file_err(path, format!("no `{name}` column: not a bridge log")))
    };
    let (kind, x, y) = (col("kind")?, col("reported_x_m")?, col("reported_y_m")?);
    let mut t = field(s, seed, title)?;
    for (line, rec) in r.records().enumerate() {
        let rec = rec.map_err(|e| file_err(path, e))?;
        if rec.get(kind) != Some("slot") {
            continue;
        }
        let num = |i: usize| -> Result<f32, TrackError> {
            rec.get(i)
                .and_then(|v| v.parse::<f32>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    file_err(
                        path,
                        format!("row {}: a position that is not a number", line + 2),
                    )
                })
        };
        t.path.push([num(x)?, num(y)?]);
    }
    if t.path.len() < 2 {
        return Err(file_err(path, "no `slot` rows"));
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_radius_by_hand() {
        // D_max 72 m, z 50 m: sqrt(5184 - 2500) = 51.807 m
        let r = coverage_radius(&Scenario::default());
        assert!((r - 51.807).abs() < 1e-3, "{r}");
    }

    #[test]
    fn a_policy_track_has_every_slot() {
        let s = Scenario::default();
        let mut p = crate::policy::baseline("tour").unwrap();
        let t = of_policy(&s, p.as_mut(), 3, "tour").unwrap();
        assert_eq!(t.path.len(), s.slots as usize + 1);
        assert_eq!(t.path[0], s.uav_start_m);
        let data = t.data.unwrap();
        assert_eq!(data.len(), s.slots as usize);
        assert!(data.iter().any(|d| *d), "the tour collects data");
        assert_eq!(t.sensors.len(), s.n_sensors);
    }

    #[test]
    fn bridge_logs_and_sitl_reports_parse() {
        let dir = std::env::temp_dir().join(format!("aerocharge-track-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let s = Scenario::default();
        let log = dir.join("log.csv");
        std::fs::write(
            &log,
            "t_s,kind,slot,target_x_m,target_y_m,target_north_m,target_east_m,target_down_m,reported_x_m,reported_y_m,reported_alt_m,sample_age_s,p_u_w,u_x,u_y,u_p,refused,detail\n\
             0.1,Armed,,,,,,,,,,,,,,,,armed\n\
             1.0,slot,1,1,2,3,4,5,110.5,101.0,50,0.1,1,0,0,0,0,\n\
             2.0,slot,2,1,2,3,4,5,120.0,102.5,50,0.1,1,0,0,0,0,\n",
        )
        .unwrap();
        let t = of_bridge_log(&s, &log, 0, "flown").unwrap();
        assert_eq!(&t.path[1..], &[[110.5, 101.0], [120.0, 102.5]]);
        assert!(t.data.is_none());
        std::fs::write(&log, "a,b\n1,2\n").unwrap();
        let e = of_bridge_log(&s, &log, 0, "x").unwrap_err().to_string();
        assert!(e.contains("not a bridge log"), "{e}");
        let rep = dir.join("sitl.json");
        std::fs::write(
            &rep,
            r#"{"seed": 4, "track": [{"slot": 1, "x_m": 105.0, "y_m": 100.0, "altitude_m": 50.0, "p_u_w": 1.0, "data_bits": 0.0},
                {"slot": 2, "x_m": 110.0, "y_m": 100.0, "altitude_m": 50.0, "p_u_w": 1.0, "data_bits": 812.0}]}"#,
        )
        .unwrap();
        let t = of_sitl_report(&s, &rep, "sitl").unwrap();
        assert_eq!(t.path.len(), 3);
        assert_eq!(t.data, Some(vec![false, true]));
        std::fs::write(&rep, "{").unwrap();
        assert!(of_sitl_report(&s, &rep, "sitl").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

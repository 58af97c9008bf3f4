//! `view`: a flight in the browser, or as an animated GIF.

use std::path::{Path, PathBuf};

use aerocharge_core::Scenario;
use aerocharge_train::view::{self, server, Flight, Source};
use anyhow::{bail, Context, Result};
use clap::Args;

use super::{load_policy, load_scenario, policy_blob};

/// `view`.
#[derive(Args)]
pub struct ViewArgs {
    /// What to show (one, or two side by side): a per-slot trace CSV (`trace`,
    /// `evaluate --trace`), a bridge log or report, a `sitl --out` report, an
    /// `evaluate --out` JSON (its policies flown again on episode --episode), or a
    /// training run directory (its policy-best.bin on evaluation episode --episode).
    files: Vec<PathBuf>,
    /// Fly these policies instead (planner, tour, ..., or weight files) on --seed.
    #[arg(long, num_args = 1..=2)]
    policy: Vec<String>,
    /// Scenario TOML of the files and policies (a run directory brings its own).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Episode seed of the field and traffic (a SITL report brings its own).
    #[arg(long)]
    seed: Option<u64>,
    /// Which episode of an `evaluate --out` file or of a run's evaluation (0-based).
    #[arg(long, default_value_t = 0)]
    episode: usize,
    /// Address to serve the page on (localhost unless told otherwise).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
    /// Write an animated GIF of the flights to this file instead of serving.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Slots per GIF frame.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..))]
    gif_step: u64,
    /// Milliseconds per GIF frame.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u32).range(10..))]
    gif_delay: u32,
}

/// A run directory's scenario: the `[scenario]` table of its config.toml.
fn run_scenario(dir: &Path) -> Result<Scenario> {
    let path = dir.join("config.toml");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let table: toml::Table =
        toml::from_str(&text).with_context(|| format!("{}: not TOML", path.display()))?;
    let Some(toml::Value::Table(sc)) = table.get("scenario") else {
        bail!(
            "{}: no [scenario] table: not a training run",
            path.display()
        );
    };
    let sc_text = toml::to_string(sc).expect("a TOML table serialises");
    Ok(aerocharge_train::scenario_file::parse(&sc_text, &path)?)
}

fn fly(s: &Scenario, name: &str, seed: u64) -> Result<Flight> {
    let blob = policy_blob(name)?;
    let mut p = load_policy(name, blob.as_deref(), s)?;
    // a weight file by its file name (`default.bin`), a baseline by its own
    let shown = match blob {
        Some(_) => Path::new(name)
            .file_name()
            .map_or_else(|| name.to_owned(), |n| n.to_string_lossy().into_owned()),
        None => name.to_owned(),
    };
    Ok(Flight::of_policy(s, p.as_mut(), seed, &shown)?)
}

/// The flights a file holds.
fn flights_of(path: &Path, a: &ViewArgs, s: &Scenario) -> Result<Vec<Flight>> {
    let seed = a.seed.unwrap_or(0);
    Ok(match view::source_of(path)? {
        Source::Trace => vec![view::of_trace(s, path, seed)?],
        Source::BridgeLog => vec![view::of_bridge_log(s, path, seed)?],
        Source::BridgeReport => vec![view::of_bridge_report(s, path, seed)?],
        Source::SitlReport => vec![view::of_sitl_report(s, path, a.seed)?],
        Source::Evaluation => {
            #[derive(serde::Deserialize)]
            struct Episode {
                seed: u64,
            }
            #[derive(serde::Deserialize)]
            struct Evaluation {
                policy: String,
                episodes: Vec<Episode>,
            }
            #[derive(serde::Deserialize)]
            #[serde(untagged)]
            enum File {
                One(Evaluation),
                Many(Vec<Evaluation>),
            }
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            let evals = match serde_json::from_str::<File>(&text)
                .with_context(|| format!("{}: not an `evaluate --out` file", path.display()))?
            {
                File::One(e) => vec![e],
                File::Many(v) => v,
            };
            let mut out = Vec::new();
            for e in evals.iter().take(2) {
                let Some(ep) = e.episodes.get(a.episode) else {
                    bail!(
                        "{}: --episode {}: the file has {} episodes",
                        path.display(),
                        a.episode,
                        e.episodes.len()
                    );
                };
                out.push(
                    fly(s, &e.policy, ep.seed).with_context(|| {
                        format!("{}: its policy `{}`", path.display(), e.policy)
                    })?,
                );
            }
            out
        }
        Source::RunDir => {
            let s = run_scenario(path)?;
            let best = path.join("policy-best.bin");
            let p = if best.is_file() {
                best
            } else {
                path.join("policy.bin")
            };
            let seed = a
                .seed
                .unwrap_or(aerocharge_train::train::EVAL_SEED + a.episode as u64);
            vec![fly(&s, &p.to_string_lossy(), seed)?]
        }
    })
}

/// Builds the flights, then serves them (or writes the GIF).
pub fn view(a: ViewArgs) -> Result<()> {
    let s = load_scenario(&a.scenario)?;
    let mut flights = Vec::new();
    for f in &a.files {
        flights.extend(flights_of(f, &a, &s)?);
    }
    for p in &a.policy {
        flights.push(fly(&s, p, a.seed.unwrap_or(0))?);
    }
    if flights.is_empty() {
        bail!("nothing to show: give a file or directory, or --policy P [P]");
    }
    if flights.len() > 2 {
        bail!(
            "{} flights: the view shows one, or two side by side",
            flights.len()
        );
    }
    if let [x, y] = flights.as_slice() {
        if x.header.sensors != y.header.sensors {
            bail!(
                "`{}` and `{}` fly different BLS fields: side by side needs the same scenario and seed",
                x.header.name,
                y.header.name
            );
        }
    }
    if let Some(path) = &a.gif {
        view::draw::gif(&flights, path, a.gif_step as usize, a.gif_delay)?;
        eprintln!("{}: {} slots", path.display(), flights[0].slots.len());
        return Ok(());
    }
    let srv = server::serve(&a.listen, server::Shared::replay(flights))?;
    eprintln!("the flight view: http://{}/ (Ctrl-C stops it)", srv.addr());
    srv.join();
    Ok(())
}

/// `--view ADDR` of `bridge` and `sitl`: a live page of the flight over
/// episode `seed` of `s`, and the server that shows it.
pub fn live(
    addr: &str,
    s: &Scenario,
    seed: u64,
    name: &str,
) -> Result<(std::sync::Arc<server::Live>, server::Server)> {
    let builder = view::FlightBuilder::new(s, seed, name)?;
    let live = server::Live::new(builder);
    let srv = server::serve(addr, live.shared())?;
    eprintln!("the live flight view: http://{}/", srv.addr());
    Ok((live, srv))
}

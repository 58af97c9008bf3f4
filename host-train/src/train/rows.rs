//! The rows of `metrics.csv` and `eval.csv`, and the evaluation seeds.

use super::*;

/// First seed of the evaluation episodes.
pub const EVAL_SEED: u64 = 1_000_000_000;

/// Header of `metrics.csv`. Every column but `wall_s` is identical between
/// two runs with the same seed on the same machine.
pub const METRICS_HEADER: &str =
    "episode,steps,return,f1,f2,f1_over_f2,final_jain,lost_bits,alpha,critic_loss,r_bar,entropy,saturated,wall_s";

/// `|u|` above which a motion component counts as saturated in
/// `metrics.csv`'s `saturated` column (the fraction of the episode's
/// `u_1`, `u_2` beyond it; 0.95 is a 19 m step).
pub const SATURATED: f32 = 0.95;

/// Header of `eval.csv`.
pub const EVAL_HEADER: &str =
    "episode,steps,return_mean,f1_mean,f1_ci95,f2_mean,f1_over_f2_mean,final_jain_mean,\
f1_per_slot_mean,f1_cumulative_mean,total_data_mean,worst_share_mean,unserved_bls_mean,border_slots_mean";

/// One row of `metrics.csv` (its columns: [`METRICS_HEADER`]).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MetricsRow {
    /// Episode index (0-based).
    pub episode: usize,
    /// Environment steps after it.
    pub steps: u64,
    /// Undiscounted return (unscaled).
    #[serde(rename = "return", serialize_with = "display")]
    pub episode_return: f32,
    /// `f1`, bit.
    #[serde(serialize_with = "display")]
    pub f1: f32,
    /// `f2`, J.
    #[serde(serialize_with = "display")]
    pub f2: f32,
    /// `f1 / f2`, bit/J.
    #[serde(serialize_with = "display")]
    pub f1_over_f2: f32,
    /// Cumulative Jain's index at the end.
    #[serde(serialize_with = "display")]
    pub final_jain: f32,
    /// Data lost to overflow, bit.
    #[serde(serialize_with = "display")]
    pub lost_bits: f32,
    /// SAC/TQC temperature (NaN where there is none).
    #[serde(serialize_with = "display")]
    pub alpha: f64,
    /// Mean critic loss over the episode's updates (0 without updates).
    #[serde(serialize_with = "display")]
    pub critic_loss: f64,
    /// VRC's `r_bar` (0 without VRC).
    #[serde(serialize_with = "display")]
    pub r_bar: f64,
    /// Mean `-log pi` of the updates' actions (NaN without updates).
    #[serde(serialize_with = "display")]
    pub entropy: f64,
    /// Fraction of `u_1`, `u_2` beyond [`SATURATED`].
    #[serde(serialize_with = "display")]
    pub saturated: f64,
    /// Wall seconds of the run so far.
    #[serde(serialize_with = "fixed3")]
    pub wall_s: f64,
}

/// One row of `eval.csv` (its columns: [`EVAL_HEADER`]).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct EvalRow {
    /// Episode index (0-based) after which it ran.
    pub episode: usize,
    /// Environment steps then.
    pub steps: u64,
    /// Mean return.
    #[serde(serialize_with = "display")]
    pub return_mean: f64,
    /// Mean `f1`, bit.
    #[serde(serialize_with = "display")]
    pub f1_mean: f64,
    /// 95 % CI half-width of that mean.
    #[serde(serialize_with = "display")]
    pub f1_ci95: f64,
    /// Mean `f2`, J.
    #[serde(serialize_with = "display")]
    pub f2_mean: f64,
    /// Mean `f1 / f2`, bit/J.
    #[serde(serialize_with = "display")]
    pub f1_over_f2_mean: f64,
    /// Mean final Jain's index.
    #[serde(serialize_with = "display")]
    pub final_jain_mean: f64,
    /// Mean `f1` on the per-slot reading of fairness, bit.
    #[serde(serialize_with = "display")]
    pub f1_per_slot_mean: f64,
    /// Mean `f1` on the cumulative reading, bit.
    #[serde(serialize_with = "display")]
    pub f1_cumulative_mean: f64,
    /// Mean total data collected, bit.
    #[serde(serialize_with = "display")]
    pub total_data_mean: f64,
    /// Mean worst-served BLS's share `min C_i / mean C`.
    #[serde(serialize_with = "display")]
    pub worst_share_mean: f64,
    /// Mean number of BLSs that delivered nothing.
    #[serde(serialize_with = "display")]
    pub unserved_bls_mean: f64,
    /// Mean number of border slots.
    #[serde(serialize_with = "display")]
    pub border_slots_mean: f64,
}

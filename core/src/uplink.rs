//! OFDMA uplink from the BLSs to the UAV (paper Eq. 7-8, C6; `docs/model.md`
//! "Uplink, OFDMA").

/// Signal-to-noise ratio in dB of a link: transmit power `p_tx_dbm`, channel
/// gain `gain_db` (`10 log10 |h|^2`) and noise power `noise_dbm` per
/// subchannel: `SNR = p_i |h|^2 / sigma^2`.
#[inline]
pub fn snr_db(p_tx_dbm: f32, gain_db: f32, noise_dbm: f32) -> f32 {
    p_tx_dbm + gain_db - noise_dbm
}

/// Achievable rate, paper Eq. 7: `R = B_i log2(1 + SNR)` in bit/s, for a
/// linear `snr` and subchannel bandwidth `bandwidth_hz` (`B_i = B / N`).
/// Computed as `B_i log1p(SNR) / ln 2`, exact also at the tiny SNRs near the
/// coverage edge.
#[inline]
pub fn rate_bps(bandwidth_hz: f32, snr: f32) -> f32 {
    bandwidth_hz * libm::log1pf(snr) * core::f32::consts::LOG2_E
}

/// Data a BLS delivers in one slot (bit): nothing when its rate misses
/// `R_th` (C6, applied to the BLSs that would transmit), else
/// `min(backlog, R (1 - tau) t_d)` with `uplink_s = (1 - tau) t_d`.
#[inline]
pub fn data_sent_bits(
    backlog_bits: f32,
    rate_bps: f32,
    rate_threshold_bps: f32,
    uplink_s: f32,
) -> f32 {
    if rate_bps < rate_threshold_bps {
        0.0
    } else {
        backlog_bits.min(rate_bps * uplink_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_is_shannon() {
        // B = 50 kHz, SNR = 1  =>  50 kbit/s
        assert!((rate_bps(50e3, 1.0) - 50e3).abs() < 0.1);
        // SNR = 15  =>  4 bit/s/Hz
        assert!((rate_bps(1e6, 15.0) - 4e6).abs() < 2.0);
        // small-SNR limit: B SNR / ln 2
        let r = rate_bps(50e3, 1e-6);
        assert!((r - 50e3 * 1e-6 / core::f32::consts::LN_2).abs() < 1e-6);
    }

    #[test]
    fn threshold_and_backlog() {
        assert_eq!(data_sent_bits(1e4, 999.0, 1e3, 0.5), 0.0);
        assert_eq!(data_sent_bits(1e4, 1e3, 1e3, 0.5), 500.0);
        assert_eq!(data_sent_bits(300.0, 6e3, 1e3, 0.5), 300.0);
    }

    #[test]
    fn snr_adds_in_db() {
        assert_eq!(snr_db(-36.0, -76.0, -110.0), -2.0);
    }
}

//! The cooperative stand-in jamming model of Sec. 8 (Eq. 40–45, Table 3).
//!
//! Units: distances in metres, k^A and k^R as in Table 3. Work resources come out around
//! 1e-8 (w_i0) and requirements around 5e-8 (R_j); every comparison in this crate is made on
//! dimensionless ratios (RSIs) or with relative tolerances, never with absolute epsilons in
//! these units.

use serde::{Deserialize, Serialize};

/// Constants of the jamming model shared by every agent and radar of a mission.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JammingModel {
    /// Closest distance d_min an agent may approach a radar, metres (Sec. 8.2: 60 m).
    pub d_min: f64,
    /// Side-lobe antenna gain G^R_side (Table 3: 0.001).
    pub g_side: f64,
    /// Decrease of k^A per kilometre flown (Sec. 8.2: 0.005 per km).
    pub k_a_loss_per_km: f64,
}

impl JammingModel {
    /// Eq. 43: w_i0 = k_i^A · G_side / d_min², the resource of an agent with coefficient
    /// `k_a` working from the d_min circle.
    pub fn initial_resource(&self, k_a: f64) -> f64 {
        k_a * self.g_side / (self.d_min * self.d_min)
    }

    /// The cost function f_c(d): the resource spent by flying `d` metres. k^A falls by
    /// `k_a_loss_per_km` per km, so f_c(d) = loss · d_km · G_side / d_min².
    pub fn cost(&self, d: f64) -> f64 {
        self.k_a_loss_per_km * (d / 1000.0) * self.g_side / (self.d_min * self.d_min)
    }

    /// k^A left after flying `d` metres from `k_a` (never below zero).
    pub fn k_a_after(&self, k_a: f64, d: f64) -> f64 {
        (k_a - self.k_a_loss_per_km * d / 1000.0).max(0.0)
    }

    /// Eq. 44: η_m = d_min² / (d_min + Δd_m)², where Δd_m is the distance from the work
    /// position to the d_min circle around the radar. `dist_to_radar` is ‖p_m − p_j0‖.
    pub fn efficiency(&self, dist_to_radar: f64) -> f64 {
        let delta = (dist_to_radar - self.d_min).max(0.0);
        let d = self.d_min + delta;
        self.d_min * self.d_min / (d * d)
    }

    /// Eq. 42: the jamming signal J_ij = k^A · G / d² of an agent at distance `d` with gain
    /// `gain` (G_side outside the main lobe).
    pub fn jamming_signal(&self, k_a: f64, gain: f64, d: f64) -> f64 {
        k_a * gain / (d * d)
    }
}

/// Eq. 41: S_j = k_j^R · σ / d_a,j⁴, the echo of the protected ally at distance `d_ally`.
pub fn echo_signal(k_r: f64, ally_rcs: f64, d_ally: f64) -> f64 {
    k_r * ally_rcs / d_ally.powi(4)
}

/// Eq. 45: R_j = S_j · (J/S)_j^burn.
pub fn requirement(k_r: f64, ally_rcs: f64, d_ally: f64, burn_through: f64) -> f64 {
    echo_signal(k_r, ally_rcs, d_ally) * burn_through
}

/// Eq. 40: (J/S)_j = Σ_i J_ij / S_j.
pub fn jamming_to_signal(signals: impl IntoIterator<Item = f64>, echo: f64) -> f64 {
    signals.into_iter().sum::<f64>() / echo
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: JammingModel = JammingModel {
        d_min: 60.0,
        g_side: 0.001,
        k_a_loss_per_km: 0.005,
    };

    #[test]
    fn magnitudes_of_the_paper() {
        // In the model's units w_i0 is about 1e-8 and R_j about 5e-8.
        let w0 = PAPER.initial_resource(0.0375);
        assert!((w0 - 1.0417e-8).abs() < 1e-11, "{w0}");
        let r1 = requirement(2e9, 5.0, 20_000.0, 1.0);
        assert!((r1 - 6.25e-8).abs() < 1e-12, "{r1}");
    }

    #[test]
    fn efficiency_and_signal_agree() {
        // w_im = η_m (w_i0 − f_c(d)) equals J of Eq. 42 with the depleted k^A.
        let (k_a, flown, at) = (0.04, 1300.0, 95.0);
        let w = PAPER.efficiency(at) * (PAPER.initial_resource(k_a) - PAPER.cost(flown));
        let j = PAPER.jamming_signal(PAPER.k_a_after(k_a, flown), PAPER.g_side, at);
        assert!((w - j).abs() < 1e-20);
        assert_eq!(PAPER.efficiency(60.0), 1.0);
        assert_eq!(PAPER.efficiency(30.0), 1.0);
    }
}

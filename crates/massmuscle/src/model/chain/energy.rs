//! The chain's energy: the integrands of the work quadratures (see
//! [`work`]) and the kinetic and elastic energies of a state.

use super::{work, Chain};
use crate::model::ends::EndCondition;

impl Chain {
    /// The work terms (see [`work`]): power delivered by segment i to its
    /// two points is `-F_i l0 epsdot_i`; the end condition delivers
    /// `F v_N` to the last mass (for a driven mass, the ergometer's force
    /// times its velocity, so that the driven mass's kinetic energy is in
    /// the balance); the muscle's power on the driven point is
    /// `-F_end v_point`; the metabolic rate is docs/model.md 12.
    #[inline]
    pub(super) fn work_rates(&self, t: f64, y: &[f64], g: &mut [f64]) {
        let act = self.activation_level(y);
        let (mut active, mut passive, mut damping, mut metabolic) = (0.0, 0.0, 0.0, 0.0);
        // Points carried from one segment to the next, as in the rhs (the
        // same arithmetic as `segment_state`).
        let (l0, mut a) = (self.l0, (0.0, 0.0));
        for i in 0..self.segments() {
            let b = if i < self.moving {
                (y[2 * i], y[2 * i + 1])
            } else {
                self.point_at(t, y, i + 1)
            };
            let (strain, rate) = Self::strain_and_rate(b.0 - a.0, b.1 - a.1, l0);
            a = b;
            if strain <= -1.0 {
                continue; // never in an accepted state: the rhs rejects it
            }
            let sf = self.segment_force(i, strain, rate, act);
            active -= sf.active * self.l0 * rate;
            passive -= sf.passive * self.l0 * rate;
            damping -= sf.damping * self.l0 * rate;
            let law = &self.segments[i];
            // An unactivated segment adds +0 (the sum starts at +0): skip
            // its rational function, with the same bits.
            if law.weight * act != 0.0 {
                metabolic += law.weight * act * law.f0 * law.force_velocity.metabolic_rate(rate);
            }
        }
        g[work::ACTIVE] = active;
        g[work::PASSIVE] = passive;
        g[work::DAMPING] = damping;
        g[work::METABOLIC] = metabolic * self.l0;
        let f = self.end_force(t, y);
        (g[work::LOAD], g[work::ON_DRIVEN_POINT]) = self.end.end_powers(self, t, y, f);
    }

    /// Kinetic energy `sum m v^2 / 2`, J.
    pub fn kinetic_energy(&self, y: &[f64]) -> f64 {
        let velocities = y[..self.mechanical_dim()].iter().skip(1).step_by(2);
        if self.point_masses[1..]
            .iter()
            .all(|&m| m == self.point_masses[1])
        {
            // Equal masses: the study's arithmetic, kept bit for bit.
            0.5 * self.point_masses[1] * velocities.map(|v| v * v).sum::<f64>()
        } else {
            0.5 * velocities
                .zip(&self.point_masses[1..])
                .map(|(v, m)| m * v * v)
                .sum::<f64>()
        }
    }

    /// Kinetic energy of a driven last mass, J (0 otherwise).
    pub fn driven_kinetic_energy(&self, t: f64) -> f64 {
        if self.end.drives_last_mass() {
            let v = self.driven_point(t).1;
            0.5 * self.point_masses[self.masses - 1] * v * v
        } else {
            0.0
        }
    }

    /// Elastic energy stored in the parallel elastic elements (up to the
    /// constant that makes it zero for infinitely short segments), J.
    pub fn passive_energy(&self, t: f64, y: &[f64]) -> f64 {
        (0..self.segments())
            .map(|i| self.segments[i].f0 * self.passive_curve.energy(self.segment_state(t, y, i).0))
            .sum::<f64>()
            * self.l0
    }

    /// Elastic energy stored in a length-controlled tendon, J.
    pub fn tendon_energy(&self, t: f64, y: &[f64]) -> f64 {
        let (EndCondition::Tendon { tendon, .. }, Some(strain)) =
            (&self.end, self.tendon_strain(t, y))
        else {
            return 0.0;
        };
        if let Some(e) = tendon.law_energy(strain) {
            return e * tendon.f0 * tendon.slack_length;
        }
        // The integral of F0 fT over the tendon's length, by Gauss-Legendre
        // on each smooth piece (exact enough: the pieces are exp and linear).
        let e_toe = tendon.toe_end();
        let mut total = 0.0;
        let mut add = |a: f64, b: f64| {
            if b <= a {
                return;
            }
            let (m, h) = (0.5 * (a + b), 0.5 * (b - a));
            const X: [f64; 5] = [
                0.0,
                0.538_469_310_105_683_1,
                -0.538_469_310_105_683_1,
                0.906_179_845_938_664,
                -0.906_179_845_938_664,
            ];
            const W: [f64; 5] = [
                0.568_888_888_888_888_9,
                0.478_628_670_499_366_5,
                0.478_628_670_499_366_5,
                0.236_926_885_056_189_1,
                0.236_926_885_056_189_1,
            ];
            for k in 0..5 {
                total += W[k] * h * tendon.curve(m + h * X[k]).0;
            }
        };
        add(0.0, strain.min(e_toe));
        add(e_toe, strain);
        total * tendon.f0 * tendon.slack_length
    }

    /// Whether any segment has parallel damping.
    pub fn has_damping(&self) -> bool {
        self.segments.iter().any(|s| s.damping != 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::random_state;
    use super::*;
    use crate::model::muscle::{Fibre, MuscleSpec, BASE_MUSCLE};
    use crate::solve::OdeSystem;

    /// Power balance: dKE/dt equals the sum of the quadrature integrands.
    #[test]
    fn power_balance_identity_holds_pointwise() {
        let mut seed = 3;
        let spec = MuscleSpec::new(BASE_MUSCLE, 5.0, 9, 0.6, Fibre::slow(), 0.2).unwrap();
        let chain = Chain::new(&spec);
        for _ in 0..10 {
            let y = random_state(&chain, &mut seed, 5.0);
            let mut dy = vec![0.0; chain.dim()];
            chain.rhs(0.0, &y, &mut dy).unwrap();
            let dke: f64 = (0..chain.segments())
                .map(|k| chain.point_mass(k + 1) * y[2 * k + 1] * dy[2 * k + 1])
                .sum();
            let mut g = [0.0; work::TOTAL];
            chain.quadrature(0.0, &y, &mut g);
            let total = g[..work::COUNT].iter().sum::<f64>();
            // Under a load the muscle's work on the free end is minus the load's.
            assert_eq!(g[work::ON_DRIVEN_POINT], -g[work::LOAD]);
            assert!(
                (dke - total).abs() <= 1e-10 * dke.abs().max(total.abs()),
                "{dke} vs {total}"
            );
        }
    }
}

//! The events of a protocol, declared once ([`EventSpec`]): the protocol's
//! run turns them into the event loop's [`Event`]s on its chain, and the
//! sensitivities (`protocol::sensitivity`) evaluate the same functions on
//! the perturbed chains to move each located event (`dt*/dp`).

use crate::model::Chain;
use crate::solve::event_loop::RootCondition;
use crate::solve::{Direction, Event};

/// An event function of a chain: `g(chain, t, y, dydt)`, where `dydt` is
/// the solver's derivative at step ends when the event reads it (see
/// [`EventSpec::solver_derivative`]) and `None` elsewhere.
pub type ChainEventFunction = Box<dyn Fn(&Chain, f64, &[f64], Option<&[f64]>) -> f64>;

/// A condition on a chain's state at a located root (see
/// [`EventSpec::accept`]).
pub type ChainRootCondition = Box<dyn Fn(&Chain, f64, &[f64]) -> bool>;

/// One event of a protocol: a sign change of `g` in `direction`, written
/// in terms of the chain so that it can be evaluated on any chain of the
/// same shape (the run's, or a perturbed one for the sensitivities).
pub struct EventSpec {
    /// What it is, e.g. [`VELOCITY_PEAK`]; the protocol's run and the
    /// sensitivities tell the events apart by it.
    pub name: &'static str,
    /// The event function.
    pub g: ChainEventFunction,
    /// Which crossing counts.
    pub direction: Direction,
    /// Whether the integration ends there.
    pub terminal: bool,
    /// A condition the state at a located root must meet, else the
    /// crossing is ignored (e.g. a velocity minimum is a shortening peak
    /// only while the free end shortens).
    pub accept: Option<ChainRootCondition>,
    /// Whether `g` reads the solver's derivative at step ends (cheaper
    /// than evaluating it, and what the run has always used); without it,
    /// `g` is given `dydt = None` everywhere. A `g` that reads it must
    /// compute the same function from `y` when given `None`: the dense
    /// output and the perturbed chains have no solver derivative.
    pub solver_derivative: bool,
    /// Whether a step whose ends show no crossing is checked inside too
    /// ([`crate::solve::Event::check_inside`]).
    pub check_inside: bool,
}

/// The name of the free end's velocity peak (simulations I and II).
pub const VELOCITY_PEAK: &str = "velocity peak";
/// The name of the strain limit (a segment at `strain-limit`).
pub const STRAIN_LIMIT: &str = "strain limit";
/// The name of an extreme of the end force (`dF_end/dt = 0`), under
/// length control.
pub const END_FORCE_EXTREME: &str = "end-force extreme";

impl EventSpec {
    /// `g` on `chain` at a point of the dense output or of a perturbed
    /// run (no solver derivative).
    pub fn value(&self, chain: &Chain, t: f64, y: &[f64]) -> f64 {
        (self.g)(chain, t, y, None)
    }

    /// The event loop's event for this spec on `chain`.
    pub fn event<'a>(&'a self, chain: &'a Chain) -> Event<'a> {
        let g = &self.g;
        Event {
            g: if self.solver_derivative {
                Box::new(move |t, y, dydt| g(chain, t, y, dydt))
            } else {
                Box::new(move |t, y, _| g(chain, t, y, None))
            },
            direction: self.direction,
            terminal: self.terminal,
            accept: self.accept.as_ref().map(|accept| {
                Box::new(move |t, y: &[f64]| accept(chain, t, y)) as RootCondition<'a>
            }),
            check_inside: self.check_inside,
        }
    }
}

/// The event loop's events for `specs` on `chain`, in their order (so a
/// located event's index is its spec's).
pub fn events_on<'a>(specs: &'a [EventSpec], chain: &'a Chain) -> Vec<Event<'a>> {
    specs.iter().map(|spec| spec.event(chain)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimulationConfig;
    use crate::protocol::behaviour;
    use crate::solve::OdeSystem;

    fn plan_of(text: &str) -> crate::config::SimulationPlan {
        SimulationConfig::from_toml_str(text)
            .unwrap()
            .resolve()
            .unwrap()
    }

    fn names(specs: &[EventSpec]) -> Vec<&'static str> {
        specs.iter().map(|s| s.name).collect()
    }

    /// The registered protocols declare the events their runs watch: a
    /// free contraction its velocity peak (terminal without `t-end`) and
    /// strain limit, length control the end force's extremes.
    #[test]
    fn the_registered_protocols_declare_their_events() {
        let free = plan_of("masses = 6\n");
        let specs = behaviour(free.protocol).events(&free);
        assert_eq!(names(&specs), [VELOCITY_PEAK, STRAIN_LIMIT]);
        assert!(specs.iter().all(|s| s.terminal));
        let to_t_end = plan_of("masses = 6\nprotocol = \"prestretch\"\nt-end = 0.05\n");
        let specs = behaviour(to_t_end.protocol).events(&to_t_end);
        assert_eq!(names(&specs), [VELOCITY_PEAK]);
        assert!(!specs[0].terminal);
        for text in [
            "masses = 6\nprotocol = \"isometric\"\nt-end = 0.05\n",
            "masses = 6\nprotocol = \"sinusoid\"\nstrain-amplitude = 0.05\nfrequency = 2\ncycles = 1\n",
            "masses = 6\nprotocol = \"ramp\"\nramp-rate = 0.5\nt-end = 0.05\n",
        ] {
            let plan = plan_of(text);
            let specs = behaviour(plan.protocol).events(&plan);
            assert_eq!(names(&specs), [END_FORCE_EXTREME], "{text}");
            assert!(!specs[0].terminal && specs[0].direction == Direction::Either);
        }
    }

    /// An event that reads the solver's derivative computes the same
    /// function without it (the dense output and the perturbed chains of
    /// the sensitivities have none).
    #[test]
    fn the_velocity_peak_is_the_same_with_and_without_the_solver_derivative() {
        let plan = plan_of("masses = 6\nactivation = 0.4\n");
        let specs = behaviour(plan.protocol).events(&plan);
        let peak = &specs[0];
        assert!(peak.solver_derivative);
        let chain = Chain::new(&plan.muscle);
        let mut y = chain.uniform_state(0.05);
        // A moving state, not only the rest.
        for (k, v) in y.iter_mut().enumerate().filter(|(i, _)| i % 2 == 1) {
            *v = -0.01 * k as f64;
        }
        let mut dydt = vec![0.0; y.len()];
        chain.enter_piece(0.0);
        chain.rhs(0.0, &y, &mut dydt).unwrap();
        let from_solver = (peak.g)(&chain, 0.0, &y, Some(&dydt));
        let from_state = peak.value(&chain, 0.0, &y);
        assert!(from_solver != 0.0);
        assert!(
            (from_solver - from_state).abs() <= 1e-12 * from_state.abs(),
            "{from_solver} {from_state}"
        );
    }
}

//! Where a step's time goes, for benches and profiling: [`Agent::step`](super::Agent::step)
//! announces each of its seven stages to a probe installed on the calling thread
//! ([`observe_stages`]), and the probe — which may read a clock — says how long each took.
//!
//! Promise: nothing a probe does reaches the episode. It is told which stage starts (or,
//! with `None`, that the step has returned), returns nothing and sees none of the agent's
//! state, so a step with a probe is the step without one (test
//! `a_probe_sees_every_stage_in_order_and_changes_nothing`). The agent itself still reads no
//! clock. With no probe installed a stage boundary costs one thread-local load and a
//! branch.

use std::cell::{Cell, RefCell};

/// The stages of [`Agent::step`](super::Agent::step), in the order it runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Stage {
    /// 1. What the last action did (collision, the history).
    LastAction,
    /// 2. The obstacle map from the frame's depth, then the frontiers (§II-A).
    Maps,
    /// 3. VLM direction scores onto the value map (§II-B, Eq. 1–3), the VLM's own time
    ///    included.
    Directions,
    /// 4. Detection → verification → segmentation → waypoints (§II-D), the oracles' own
    ///    time included.
    Detections,
    /// 5. One plan from here: the planning region copied out of the map. The search itself
    ///    is lazy and runs in [`Stage::Act`], as far as the questions asked there need.
    Plan,
    /// 6. The action by phase: frontier choice (the planner's search), the history
    ///    fallback, the navigator or the PointNav oracle.
    Act,
    /// 7. The step record and its hash link.
    Record,
}

impl Stage {
    pub const ALL: [Stage; 7] =
        [Stage::LastAction, Stage::Maps, Stage::Directions, Stage::Detections, Stage::Plan, Stage::Act, Stage::Record];

    /// The stage's place in [`Stage::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// A short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Stage::LastAction => "last action",
            Stage::Maps => "maps",
            Stage::Directions => "directions",
            Stage::Detections => "detections",
            Stage::Plan => "plan",
            Stage::Act => "act",
            Stage::Record => "record",
        }
    }
}

/// A stage probe: called with `Some(stage)` as each stage starts and `None` once the step
/// has returned (also when it returns an error).
pub type Probe = Box<dyn FnMut(Option<Stage>)>;

thread_local! {
    static PROBE: RefCell<Option<Probe>> = const { RefCell::new(None) };
    /// Whether `PROBE` holds a probe: a plain flag (no destructor to register, no borrow
    /// to take), so that a stage boundary without a probe is one thread-local load.
    static ACTIVE: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with `probe` told of every stage of every agent step `f` takes on this thread;
/// the probe installed before (if any) is back afterwards, also when `f` panics.
pub fn observe_stages<R>(probe: Probe, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<Probe>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let before = self.0.take();
            ACTIVE.with(|a| a.set(before.is_some()));
            PROBE.with(|p| *p.borrow_mut() = before);
        }
    }
    let _restore = Restore(PROBE.with(|p| p.borrow_mut().replace(probe)));
    ACTIVE.with(|a| a.set(true));
    f()
}

/// Tells the probe, if one is installed, that `stage` starts (`None`: the step returned).
#[inline]
pub(super) fn enter(stage: Option<Stage>) {
    if !ACTIVE.with(Cell::get) {
        return;
    }
    PROBE.with(|p| {
        // A probe that steps an agent itself would find the cell borrowed: it is not told
        // of that inner step's stages (they are its own time).
        if let Ok(mut p) = p.try_borrow_mut() {
            if let Some(probe) = p.as_mut() {
                probe(stage);
            }
        }
    });
}

/// Tells the probe the step has returned when dropped: at every return of
/// [`Agent::step`](super::Agent::step), an error's included.
pub(super) struct StepEnd;

impl Drop for StepEnd {
    fn drop(&mut self) {
        enter(None);
    }
}

//! The arc trigger (§3.6): the arc floods the frame with light, so a jump
//! of the global mean luminance over its running baseline starts a weld;
//! debounced (a minimum interval between starts and a confirmation delay)
//! and with hysteresis (the arc is off only when the level falls well back).

use std::time::Duration;

/// Settings of the trigger.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcParams {
    /// Arc on when the mean rises by this factor over the baseline.
    pub on_ratio: f64,
    /// Arc off when the mean falls below this factor of the baseline.
    pub off_ratio: f64,
    /// Frames the level must hold before the change counts.
    pub confirm_frames: u32,
    /// Shortest time between two arc starts.
    pub min_interval: Duration,
}

impl Default for ArcParams {
    fn default() -> Self {
        Self {
            on_ratio: 1.35,
            off_ratio: 1.15,
            confirm_frames: 2,
            min_interval: Duration::from_millis(800),
        }
    }
}

/// What the trigger saw on a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ArcEdge {
    /// No edge on this frame.
    #[default]
    None,
    /// The arc struck; the time is that of the first bright frame.
    Started(Duration),
    /// The arc went out; the time is that of the first dark frame.
    Stopped(Duration),
}

/// The trigger's state.
#[derive(Debug, Clone, PartialEq)]
pub struct ArcTrigger {
    /// The trigger's settings.
    pub params: ArcParams,
    baseline: Option<f64>,
    on: bool,
    pending: u32,
    pending_since: Duration,
    last_start: Option<Duration>,
}

impl ArcTrigger {
    /// A trigger with no baseline yet and the arc off.
    pub fn new(params: ArcParams) -> Self {
        Self {
            params,
            baseline: None,
            on: false,
            pending: 0,
            pending_since: Duration::ZERO,
            last_start: None,
        }
    }

    /// Whether the arc burns now.
    pub fn is_on(&self) -> bool {
        self.on
    }

    /// Feeds one frame's mean luminance (0–255) taken at `t`.
    pub fn feed(&mut self, t: Duration, mean: f64) -> ArcEdge {
        let base = *self.baseline.get_or_insert(mean);
        let p = self.params;
        let change = if self.on {
            mean < base * p.off_ratio
        } else {
            mean > base * p.on_ratio
        };
        if !change {
            self.pending = 0;
            if !self.on {
                // Follow slow lighting changes while the arc is off.
                self.baseline = Some(0.95 * base + 0.05 * mean);
            }
            return ArcEdge::None;
        }
        if self.pending == 0 {
            self.pending_since = t;
        }
        self.pending += 1;
        if self.pending < p.confirm_frames {
            return ArcEdge::None;
        }
        self.pending = 0;
        if self.on {
            self.on = false;
            return ArcEdge::Stopped(self.pending_since);
        }
        if self
            .last_start
            .is_some_and(|s| self.pending_since.saturating_sub(s) < p.min_interval)
        {
            return ArcEdge::None;
        }
        self.on = true;
        self.last_start = Some(self.pending_since);
        ArcEdge::Started(self.pending_since)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flashes_are_debounced_and_the_arc_has_hysteresis() {
        let mut a = ArcTrigger::new(ArcParams::default());
        let ms = Duration::from_millis;
        let mut t = 0;
        let mut feed = |a: &mut ArcTrigger, v: f64| {
            t += 33;
            a.feed(ms(t), v)
        };
        for _ in 0..10 {
            assert_eq!(feed(&mut a, 60.0), ArcEdge::None);
        }
        // One bright frame (a flash) is not an arc.
        assert_eq!(feed(&mut a, 150.0), ArcEdge::None);
        assert_eq!(feed(&mut a, 60.0), ArcEdge::None);
        // Two are; the start is dated at the first.
        assert_eq!(feed(&mut a, 150.0), ArcEdge::None);
        assert_eq!(feed(&mut a, 150.0), ArcEdge::Started(ms(33 * 13)));
        // Dimming to 1.2× the baseline is still arc (hysteresis).
        for _ in 0..5 {
            assert_eq!(feed(&mut a, 75.0), ArcEdge::None);
        }
        assert_eq!(feed(&mut a, 60.0), ArcEdge::None);
        assert!(matches!(feed(&mut a, 60.0), ArcEdge::Stopped(_)));
        // A restrike within the minimum interval is not a new weld.
        feed(&mut a, 150.0);
        assert_eq!(feed(&mut a, 150.0), ArcEdge::None);
        assert!(!a.is_on());
    }
}

//! What a particle is.

/// The role of a particle. Wall particles take part in the pressure equation (their pressure is
/// what wall probes read); dummy particles behind them only fill the number density. A fluid
/// particle that has left an open tank over its walls is spilled: out of the flow for good
/// (see `Simulation::spill`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    Fluid = 0,
    Wall = 1,
    Dummy = 2,
    Spilled = 3,
}

impl Kind {
    /// From the integer code used by the Python side (0 fluid, 1 wall, 2 dummy).
    pub fn from_code(code: u8) -> Option<Kind> {
        match code {
            0 => Some(Kind::Fluid),
            1 => Some(Kind::Wall),
            2 => Some(Kind::Dummy),
            _ => None,
        }
    }

    /// Fluid and wall particles carry a pressure (and have neighbour lists); dummies and
    /// spilled particles do not.
    #[inline(always)]
    pub fn has_pressure(self) -> bool {
        matches!(self, Kind::Fluid | Kind::Wall)
    }
}

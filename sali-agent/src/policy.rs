//! Which policy the loop runs: DUET alone, or SALI (DUET plus the imagination node encoder, score head and γ).

use sali_policy::{GlocalTextPathNavCMT, SaliPolicy};

/// The loop's policy. A SALI policy without imagination inputs is DUET call for call, so one loop serves both.
#[derive(Debug, Clone, Copy)]
pub enum Policy<'a> {
    /// DUET's `GlocalTextPathNavCMT` (reality only).
    Duet(&'a GlocalTextPathNavCMT),
    /// SALI: imagination nodes and merged features reach the global branch.
    Sali(&'a SaliPolicy),
}

impl<'a> Policy<'a> {
    /// The DUET part (language, panorama and local branches, the real-node global branch).
    pub fn duet(&self) -> &'a GlocalTextPathNavCMT {
        match *self {
            Policy::Duet(m) => m,
            Policy::Sali(s) => s.duet(),
        }
    }

    /// The SALI policy, when this is one.
    pub fn sali(&self) -> Option<&'a SaliPolicy> {
        match *self {
            Policy::Duet(_) => None,
            Policy::Sali(s) => Some(s),
        }
    }
}

impl<'a> From<&'a GlocalTextPathNavCMT> for Policy<'a> {
    fn from(m: &'a GlocalTextPathNavCMT) -> Self {
        Policy::Duet(m)
    }
}

impl<'a> From<&'a SaliPolicy> for Policy<'a> {
    fn from(s: &'a SaliPolicy) -> Self {
        Policy::Sali(s)
    }
}

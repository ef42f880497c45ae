//! Which burn device the core computes on. `flex` (pure-Rust CPU) is the default; the design
//! card's `ndarray` backend is kept behind the `ndarray` cargo feature and compared in the
//! benchmark.

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// A CPU backend choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// burn-flex, the default.
    #[default]
    Flex,
    /// burn-ndarray (deprecated upstream in burn 0.22; needs the `ndarray` feature).
    Ndarray,
}

impl Backend {
    /// Parses `flex` or `ndarray`.
    pub fn parse(name: &str) -> Result<Self, CoreError> {
        match name {
            "flex" => Ok(Self::Flex),
            "ndarray" => Ok(Self::Ndarray),
            other => Err(CoreError::InvalidConfig {
                field: "backend",
                value: other.to_string(),
                reason: "expected flex or ndarray",
            }),
        }
    }

    /// The name used in configs and benchmark output.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flex => "flex",
            Self::Ndarray => "ndarray",
        }
    }

    /// The inference device of this backend.
    pub fn device(self) -> Result<Device, CoreError> {
        match self {
            Self::Flex => Ok(Device::flex()),
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            Self::Ndarray => Ok(Device::ndarray()),
            #[cfg(not(feature = "ndarray"))]
            Self::Ndarray => Err(CoreError::InvalidConfig {
                field: "backend",
                value: "ndarray".into(),
                reason: "this build lacks the `ndarray` feature (cargo build --features rz_core/ndarray)",
            }),
        }
    }
}

/// Runs `init` right after seeding `device`'s random stream with `seed`, holding a process-wide
/// lock. The backend's stream is global: without the lock, two initialisations on different
/// threads (parallel trainers, tests) draw from each other's seeds, and their weights depend on
/// the timing.
pub fn seeded<T>(device: &Device, seed: u64, init: impl FnOnce() -> T) -> T {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
    device.seed(seed);
    init()
}

/// [`seeded`] for a module, with every parameter drawn before the lock is released: burn
/// initialises parameters lazily, at their first use, so a module merely built under the lock
/// still draws from whatever the global stream holds when it is first used. The draws happen in
/// the module's visiting order, not in the order of first use, so weights differ from
/// [`seeded`]'s for the same seed: tests use it; training keeps [`seeded`], whose draw order
/// every committed run was made with.
pub fn seeded_module<M: burn::module::Module>(
    device: &Device,
    seed: u64,
    init: impl FnOnce() -> M,
) -> M {
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Tensor;
    struct Draw;
    impl ModuleVisitor for Draw {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    seeded(device, seed, || {
        let m = init();
        m.visit(&mut Draw);
        m
    })
}

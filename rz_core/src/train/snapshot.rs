//! Lossless resume: everything a [`Trainer`] holds besides its configuration, its networks and
//! its optimiser (which checkpoints store as burnpack files) — the replay buffers with every
//! stored episode, every random stream, the collectors' episodes in progress (environment
//! physics, step counters, partial episodes and returns), the Reanalyse cursor and the
//! refreshing adversary's whole PPO learner (actor, critic, log σ, Adam, normalisers, its
//! environments). Taken between two iterations (the only time a caller can take it), it lets
//! a restored run draw exactly the numbers the uninterrupted one would have.
//!
//! Pure data: `rz_store` writes it (`checkpoint/trainer_state.bin`) and reads it back.

use super::{LearnerKind, Stream, Trainer};
use crate::adversary::LearnedAttacker;
use crate::error::CoreError;
use crate::replay::{ReplayBuffer, ReplaySnapshot};
use crate::rng::RngState;
use crate::robust::AdaptiveWeights;

pub use super::collect::{CollectorSnapshot, SlotSnapshot};
pub use super::reanalyse::ReanalyseSnapshot;
pub use super::refresh::RefreshSnapshot;

/// One stream's buffer and, online, its collector.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamSnapshot {
    /// The replay buffer.
    pub buffer: ReplaySnapshot,
    /// The collector filling it (absent offline).
    pub collector: Option<CollectorSnapshot>,
}

/// A trainer's state between iterations (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainerSnapshot {
    /// Environment steps when taken (checked against the checkpoint's counters on import).
    pub env_steps: u64,
    /// Learner updates when taken (checked likewise).
    pub updates: u64,
    /// The learner's replay-sampling stream.
    pub learner_rng: RngState,
    /// RobustZero's adaptive weights, bit for bit (absent for S-MuZero variants).
    pub weights: Option<AdaptiveWeights>,
    /// D_WC (S-MuZero variants: absent unless `smuzero-worst`).
    pub wc: Option<StreamSnapshot>,
    /// D_RC (the one stream of `smuzero` and `smuzero-random`).
    pub rc: Option<StreamSnapshot>,
    /// The Reanalyse cursor, when Reanalyse is on.
    pub reanalyse: Option<ReanalyseSnapshot>,
    /// The refreshing worst-case adversary, when the run has one.
    pub refresh: Option<RefreshSnapshot>,
}

fn mismatch(what: &'static str, saved: bool) -> CoreError {
    CoreError::Snapshot {
        what,
        reason: if saved {
            "the saved run has it but this one does not (was config.json changed?)".into()
        } else {
            "this run has it but the saved state does not (was config.json changed?)".into()
        },
    }
}

fn export_stream(s: &Option<Stream>) -> Result<Option<StreamSnapshot>, CoreError> {
    s.as_ref()
        .map(|s| {
            Ok(StreamSnapshot {
                buffer: s.buffer.snapshot(),
                // A collector whose environments cannot save their state (a gymnasium
                // worker) is left out: a resumed run restarts its episodes in progress.
                collector: s
                    .collector
                    .as_ref()
                    .filter(|c| c.can_snapshot())
                    .map(|c| c.export_state())
                    .transpose()?,
            })
        })
        .transpose()
}

impl Trainer {
    /// The state a checkpoint needs besides networks, optimiser and config (see the module
    /// docs).
    pub fn export_state(&self) -> Result<TrainerSnapshot, CoreError> {
        let (learner_rng, weights) = match &self.learner {
            LearnerKind::Plain(l) => (l.rng_state()?, None),
            LearnerKind::Robust(l) => (l.rng_state()?, Some(l.weights())),
        };
        Ok(TrainerSnapshot {
            env_steps: self.env_steps,
            updates: self.updates(),
            learner_rng,
            weights,
            wc: export_stream(&self.wc)?,
            rc: export_stream(&self.rc)?,
            reanalyse: self
                .reanalyse
                .as_ref()
                .map(|r| r.export_state())
                .transpose()?,
            refresh: self
                .refresh
                .as_ref()
                .map(|r| r.export_state())
                .transpose()?,
        })
    }

    /// Continues from `s`: call after [`Trainer::restore`] (networks, optimiser, counters of
    /// the same checkpoint) and, for a run that refreshes its adversary, after
    /// [`Trainer::enable_adversary_refresh`]. The D_WC collector then plays the restored
    /// adversary's policy, as it did when the state was taken.
    pub fn import_state(&mut self, s: TrainerSnapshot) -> Result<(), CoreError> {
        if (s.env_steps, s.updates) != (self.env_steps, self.updates()) {
            return Err(CoreError::Snapshot {
                what: "counters",
                reason: format!(
                    "saved at {} env steps / {} updates, but the checkpoint's weights are at {} / {} (a state from another checkpoint, or offline, other bags)",
                    s.env_steps,
                    s.updates,
                    self.env_steps,
                    self.updates()
                ),
            });
        }
        let obs_dim = self.spec.obs_dim;
        let k = self.cfg.search.num_sampled_actions as usize;
        let space = &self.spec.action_space;
        let (dc, dd) = (space.continuous_dim(), space.discrete_dim());
        for (saved, name) in [(&s.wc, "worst-case stream"), (&s.rc, "random-case stream")] {
            for ep in saved.iter().flat_map(|st| &st.buffer.episodes) {
                ep.check_shapes(obs_dim, k, dc, dd)
                    .map_err(|e| CoreError::Snapshot {
                        what: name,
                        reason: e.to_string(),
                    })?;
            }
        }
        import_stream(&mut self.wc, s.wc, "worst-case stream")?;
        import_stream(&mut self.rc, s.rc, "random-case stream")?;
        match (&mut self.reanalyse, s.reanalyse) {
            (Some(r), Some(saved)) => r.import_state(saved)?,
            (None, None) => {}
            (_, saved) => return Err(mismatch("reanalyse cursor", saved.is_some())),
        }
        self.import_learner(s.learner_rng, s.weights)?;
        self.import_refresh(s.refresh)
    }

    fn import_learner(
        &mut self,
        rng: RngState,
        weights: Option<AdaptiveWeights>,
    ) -> Result<(), CoreError> {
        match (&mut self.learner, weights) {
            (LearnerKind::Plain(l), None) => l.set_rng_state(rng),
            (LearnerKind::Robust(l), Some(w)) => {
                l.set_weights(w);
                l.set_rng_state(rng)
            }
            (_, w) => Err(mismatch("adaptive weights (robustzero)", w.is_some())),
        }
    }

    fn import_refresh(&mut self, saved: Option<RefreshSnapshot>) -> Result<(), CoreError> {
        match (&mut self.refresh, saved) {
            (Some(r), Some(saved)) => {
                r.import_state(saved)?;
                let attacker: LearnedAttacker = r.attacker();
                self.set_wc_attacker(&attacker);
                Ok(())
            }
            (None, None) => Ok(()),
            (_, saved) => Err(mismatch("refreshing adversary", saved.is_some())),
        }
    }
}

fn import_stream(
    stream: &mut Option<Stream>,
    saved: Option<StreamSnapshot>,
    what: &'static str,
) -> Result<(), CoreError> {
    match (stream.as_mut(), saved) {
        (None, None) => Ok(()),
        (Some(st), Some(saved)) => {
            match (st.collector.as_mut(), saved.collector) {
                (Some(c), Some(sc)) => c.import_state(sc)?,
                (Some(c), None) if !c.can_snapshot() => {}
                (None, None) => {}
                (_, sc) => return Err(mismatch(what, sc.is_some())),
            }
            st.buffer = ReplayBuffer::from_snapshot(saved.buffer);
            Ok(())
        }
        (_, saved) => Err(mismatch(what, saved.is_some())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adversary::ppo::PpoConfig;
    use crate::adversary::{AdvAlgo, Mlp, RunningNorm};
    use crate::config::{Algo, TrainConfig};
    use crate::env::EnvKind;
    use crate::perturb::{Attacker, Epsilon};
    use burn::tensor::Device;

    fn tiny(algo: Algo) -> TrainConfig {
        tiny_on(EnvKind::Cartpole, algo)
    }

    fn tiny_on(env: EnvKind, algo: Algo) -> TrainConfig {
        let mut cfg = TrainConfig::for_env(env, 9, 100_000);
        cfg.algo = algo;
        cfg.num_envs = 3;
        cfg.batch_size = 16;
        cfg.min_replay_steps = 64;
        cfg.steps_per_iteration = 48;
        cfg.reanalyse_steps_per_iteration = 16;
        cfg.search.num_simulations = 4;
        cfg.net.latent_dim = 16;
        cfg.net.hidden = 16;
        cfg.net.head_hidden = 16;
        cfg.robust.eps = 0.1;
        cfg
    }

    const PPO: PpoConfig = PpoConfig {
        num_envs: 2,
        rollout_steps: 16,
        epochs: 1,
        minibatch: 16,
        learning_rate: 1e-3,
        gamma: 0.99,
        gae_lambda: 0.95,
        clip: 0.2,
        value_coef: 0.5,
        entropy_coef: 0.0,
        max_grad_norm: 0.5,
        hidden: 8,
        init_log_std: 0.0,
    };

    /// An untrained learned adversary (the refresh's starting point).
    fn adversary() -> LearnedAttacker {
        let device = Device::flex();
        let eps = Epsilon::new(0.1).expect("eps");
        LearnedAttacker::new(
            AdvAlgo::Ppo,
            crate::net::backend::seeded(&device, 17, || Mlp::new(4, 8, 4, &device)),
            RunningNorm::new(4),
            eps,
            device,
        )
    }

    fn trainer(cfg: &TrainConfig, refresh: bool) -> Trainer {
        let adv = adversary();
        let factory: super::super::AttackerFactory =
            Box::new(move |_| Box::new(adv.with_eps(adv.eps())));
        let mut t = Trainer::new(cfg.clone(), Some(factory)).expect("trainer");
        if refresh {
            t.enable_adversary_refresh(&adversary(), PPO, 0)
                .expect("refresh");
        }
        t
    }

    /// A trainer restored from `a` the way `rz_train --resume` does it: a fresh one for the
    /// same config given `a`'s networks, optimiser, counters, then its state.
    fn restored(a: &Trainer, refresh: bool) -> Trainer {
        let mut b = trainer(&a.cfg, false);
        let l = a.learner();
        let optim = l.optimizer_bytes().expect("optimiser");
        let ctr = l.consistency().cloned();
        b.restore(
            l.muzero().clone(),
            ctr,
            optim,
            l.weights(),
            a.env_steps,
            a.updates(),
        )
        .expect("restore");
        if refresh {
            let done = a.adversary_refresh().map_or(0, |r| r.refreshes());
            b.enable_adversary_refresh(&adversary(), PPO, done)
                .expect("refresh");
        }
        b.import_state(a.export_state().expect("export"))
            .expect("import");
        b
    }

    /// The report without its clock (`timing` measures, it is not state).
    fn report(r: &super::super::IterationReport) -> String {
        let mut r = r.clone();
        r.timing = Default::default();
        format!("{r:?}")
    }

    fn check_resume_is_exact(cfg: &TrainConfig, refresh: bool, before: usize, after: usize) {
        let mut a = trainer(cfg, refresh);
        for _ in 0..before {
            a.iterate().expect("iterates");
        }
        let mut b = restored(&a, refresh);
        for i in 0..after {
            let (ra, rb) = (a.iterate().expect("a"), b.iterate().expect("b"));
            assert_eq!(report(&ra), report(&rb), "iteration {i} after the resume");
        }
        let (mut sa, mut sb) = (a.export_state().expect("a"), b.export_state().expect("b"));
        for s in [&mut sa, &mut sb] {
            if let Some(r) = s.refresh.as_mut() {
                r.wall_s = 0.0; // a clock, not state
                // burn writes the optimiser's tensors in hash-map order, which differs from
                // one serialisation to the next, so its bytes are not compared; the
                // adversary's networks being equal after refreshes made since the resume
                // shows that its Adam state was continued.
                assert!(!r.ppo.optimizer.is_empty());
                r.ppo.optimizer.clear();
            }
        }
        assert_eq!(sa, sb);
        let outcome = |t: &mut Trainer| t.evaluate(2, 3).expect("eval");
        assert_eq!(outcome(&mut a), outcome(&mut b));
    }

    #[test]
    fn smuzero_resumes_exactly() {
        check_resume_is_exact(&tiny(Algo::Smuzero), false, 3, 4);
    }

    #[test]
    fn pendulum_smuzero_random_resumes_exactly() {
        let mut cfg = tiny_on(EnvKind::Pendulum, Algo::SmuzeroRandom);
        cfg.search.num_sampled_actions = 4;
        cfg.search.root_uniform_samples = 1;
        check_resume_is_exact(&cfg, false, 3, 3);
    }

    #[test]
    fn robustzero_with_a_refreshing_adversary_resumes_exactly() {
        let mut cfg = tiny(Algo::Robustzero);
        cfg.robust.adversary_refresh_every = 96;
        cfg.robust.adversary_refresh_steps = 32;
        // Resumed after the first refresh; two more fall after the resume.
        check_resume_is_exact(&cfg, true, 3, 5);
    }

    #[test]
    fn a_state_that_does_not_fit_is_refused() {
        let a = trainer(&tiny(Algo::Smuzero), false);
        let mut s = a.export_state().expect("export");
        s.env_steps += 1;
        let mut b = trainer(&tiny(Algo::Smuzero), false);
        let err = b.import_state(s).expect_err("counters differ");
        assert!(err.to_string().contains("counters"), "{err}");
        let mut s = a.export_state().expect("export");
        s.wc = s.rc.clone();
        let err = b.import_state(s).expect_err("no D_WC here");
        assert!(err.to_string().contains("worst-case stream"), "{err}");
        let mut s = a.export_state().expect("export");
        if let Some(c) = s.rc.as_mut().and_then(|r| r.collector.as_mut()) {
            c.slots[0].env.physics.pop();
        }
        assert!(b.import_state(s).is_err());
    }
}

//! Default topic names of the RobustZero graph, as recorded in bags.

/// Clean observations published by the simulator.
pub const OBSERVATION_CLEAN: &str = "/rz/observation/clean";
/// Observations the agent sees (perturbed by the attacker when one runs).
pub const OBSERVATION: &str = "/rz/observation";
/// The agent's actions.
pub const ACTION: &str = "/rz/action";
/// The simulator's reward and termination feedback.
pub const STEP_FEEDBACK: &str = "/rz/step_feedback";
/// The attacker's perturbation records.
pub const PERTURBATION: &str = "/rz/perturbation";
/// The agent's search results (root value, sampled actions, visit policy).
pub const SEARCH_INFO: &str = "/rz/search_info";
/// The agent's running diagnostics.
pub const DIAGNOSTICS: &str = "/rz/diagnostics";

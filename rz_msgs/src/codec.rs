//! [`RosMessage`] for every message: the `.msg` texts and the field-by-field CDR layout.

use crate::MsgError;
use crate::cdr::{CdrReader, CdrWriter};
use crate::messages::{
    Action, AgentDiagnostics, Header, Observation, PerturbationInfo, SearchInfo, StepFeedback, Time,
};
use crate::schema::{Dependency, HEADER_DEPS, RosMessage};

fn put_time(w: &mut CdrWriter, t: &Time) {
    w.i32(t.sec);
    w.u32(t.nanosec);
}

fn get_time(r: &mut CdrReader<'_>) -> Result<Time, MsgError> {
    Ok(Time {
        sec: r.i32()?,
        nanosec: r.u32()?,
    })
}

fn put_header(w: &mut CdrWriter, h: &Header) {
    put_time(w, &h.stamp);
    w.string(&h.frame_id);
}

fn get_header(r: &mut CdrReader<'_>) -> Result<Header, MsgError> {
    Ok(Header {
        stamp: get_time(r)?,
        frame_id: r.string("header.frame_id")?,
    })
}

impl RosMessage for Observation {
    const NAME: &'static str = "Observation";
    const MSG_TEXT: &'static str = include_str!("../rz_msgs/msg/Observation.msg");
    const DEPENDENCIES: &'static [Dependency] = HEADER_DEPS;

    fn size_hint(&self) -> usize {
        48 + self.header.frame_id.len() + 8 * self.data.len()
    }
    fn encode_body(&self, w: &mut CdrWriter) {
        put_header(w, &self.header);
        w.u64(self.episode);
        w.u32(self.step);
        w.f64_seq(&self.data);
    }
    fn decode_body(r: &mut CdrReader<'_>) -> Result<Self, MsgError> {
        Ok(Self {
            header: get_header(r)?,
            episode: r.u64()?,
            step: r.u32()?,
            data: r.f64_seq("data")?,
        })
    }
}

impl RosMessage for Action {
    const NAME: &'static str = "Action";
    const MSG_TEXT: &'static str = include_str!("../rz_msgs/msg/Action.msg");
    const DEPENDENCIES: &'static [Dependency] = HEADER_DEPS;

    fn size_hint(&self) -> usize {
        72 + self.header.frame_id.len() + 8 * (self.continuous.len() + self.discrete.len())
    }
    fn encode_body(&self, w: &mut CdrWriter) {
        put_header(w, &self.header);
        put_time(w, &self.observation_stamp);
        w.u64(self.episode);
        w.u32(self.step);
        w.f64_seq(&self.continuous);
        w.i64_seq(&self.discrete);
        w.u8(self.source);
        w.f32(self.latency_ms);
    }
    fn decode_body(r: &mut CdrReader<'_>) -> Result<Self, MsgError> {
        Ok(Self {
            header: get_header(r)?,
            observation_stamp: get_time(r)?,
            episode: r.u64()?,
            step: r.u32()?,
            continuous: r.f64_seq("continuous")?,
            discrete: r.i64_seq("discrete")?,
            source: r.u8()?,
            latency_ms: r.f32()?,
        })
    }
}

impl RosMessage for StepFeedback {
    const NAME: &'static str = "StepFeedback";
    const MSG_TEXT: &'static str = include_str!("../rz_msgs/msg/StepFeedback.msg");
    const DEPENDENCIES: &'static [Dependency] = HEADER_DEPS;

    fn size_hint(&self) -> usize {
        104 + self.header.frame_id.len()
    }
    fn encode_body(&self, w: &mut CdrWriter) {
        put_header(w, &self.header);
        w.u64(self.episode);
        w.u32(self.step);
        w.f64(self.reward);
        w.bool(self.terminated);
        w.bool(self.truncated);
        w.f64(self.episode_return);
    }
    fn decode_body(r: &mut CdrReader<'_>) -> Result<Self, MsgError> {
        Ok(Self {
            header: get_header(r)?,
            episode: r.u64()?,
            step: r.u32()?,
            reward: r.f64()?,
            terminated: r.bool("terminated")?,
            truncated: r.bool("truncated")?,
            episode_return: r.f64()?,
        })
    }
}

impl RosMessage for PerturbationInfo {
    const NAME: &'static str = "PerturbationInfo";
    const MSG_TEXT: &'static str = include_str!("../rz_msgs/msg/PerturbationInfo.msg");
    const DEPENDENCIES: &'static [Dependency] = HEADER_DEPS;

    fn size_hint(&self) -> usize {
        96 + self.header.frame_id.len()
            + self.mode.len()
            + self.eps_unit.len()
            + 8 * (self.clean.len() + self.perturbed.len())
    }
    fn encode_body(&self, w: &mut CdrWriter) {
        put_header(w, &self.header);
        put_time(w, &self.observation_stamp);
        w.u64(self.episode);
        w.u32(self.step);
        w.string(&self.mode);
        w.f64(self.eps);
        w.string(&self.eps_unit);
        w.f64_seq(&self.clean);
        w.f64_seq(&self.perturbed);
        w.f64(self.linf);
    }
    fn decode_body(r: &mut CdrReader<'_>) -> Result<Self, MsgError> {
        Ok(Self {
            header: get_header(r)?,
            observation_stamp: get_time(r)?,
            episode: r.u64()?,
            step: r.u32()?,
            mode: r.string("mode")?,
            eps: r.f64()?,
            eps_unit: r.string("eps_unit")?,
            clean: r.f64_seq("clean")?,
            perturbed: r.f64_seq("perturbed")?,
            linf: r.f64()?,
        })
    }
}

impl RosMessage for SearchInfo {
    const NAME: &'static str = "SearchInfo";
    const MSG_TEXT: &'static str = include_str!("../rz_msgs/msg/SearchInfo.msg");
    const DEPENDENCIES: &'static [Dependency] = HEADER_DEPS;

    fn size_hint(&self) -> usize {
        96 + self.header.frame_id.len()
            + 8 * (self.sampled_continuous.len() + self.sampled_discrete.len())
            + 4 * self.visit_policy.len()
    }
    fn encode_body(&self, w: &mut CdrWriter) {
        put_header(w, &self.header);
        put_time(w, &self.observation_stamp);
        w.u64(self.episode);
        w.u32(self.step);
        w.f32(self.root_value);
        w.u32(self.num_simulations);
        w.u32(self.num_sampled);
        w.u32(self.continuous_dim);
        w.u32(self.discrete_dim);
        w.f64_seq(&self.sampled_continuous);
        w.i64_seq(&self.sampled_discrete);
        w.f32_seq(&self.visit_policy);
    }
    fn decode_body(r: &mut CdrReader<'_>) -> Result<Self, MsgError> {
        Ok(Self {
            header: get_header(r)?,
            observation_stamp: get_time(r)?,
            episode: r.u64()?,
            step: r.u32()?,
            root_value: r.f32()?,
            num_simulations: r.u32()?,
            num_sampled: r.u32()?,
            continuous_dim: r.u32()?,
            discrete_dim: r.u32()?,
            sampled_continuous: r.f64_seq("sampled_continuous")?,
            sampled_discrete: r.i64_seq("sampled_discrete")?,
            visit_policy: r.f32_seq("visit_policy")?,
        })
    }
}

impl RosMessage for AgentDiagnostics {
    const NAME: &'static str = "AgentDiagnostics";
    const MSG_TEXT: &'static str = include_str!("../rz_msgs/msg/AgentDiagnostics.msg");
    const DEPENDENCIES: &'static [Dependency] = HEADER_DEPS;

    fn size_hint(&self) -> usize {
        64 + self.header.frame_id.len()
    }
    fn encode_body(&self, w: &mut CdrWriter) {
        put_header(w, &self.header);
        w.u64(self.observations_received);
        w.u64(self.actions_published);
        w.u64(self.deadline_misses);
        w.u64(self.rejected_observations);
        w.f32(self.latency_p50_ms);
        w.f32(self.latency_p99_ms);
        w.f32(self.latency_max_ms);
        w.u64(self.lost_observations);
        w.u64(self.publishers_seen);
        w.u64(self.unexpected_publishers);
        w.u64(self.runs_followed);
        w.u64(self.observation_gaps);
    }
    fn decode_body(r: &mut CdrReader<'_>) -> Result<Self, MsgError> {
        Ok(Self {
            header: get_header(r)?,
            observations_received: r.u64()?,
            actions_published: r.u64()?,
            deadline_misses: r.u64()?,
            rejected_observations: r.u64()?,
            latency_p50_ms: r.f32()?,
            latency_p99_ms: r.f32()?,
            latency_max_ms: r.f32()?,
            lost_observations: r.u64()?,
            publishers_seen: r.u64()?,
            unexpected_publishers: r.u64()?,
            runs_followed: r.u64()?,
            observation_gaps: r.u64()?,
        })
    }
}

//! CDR decoder: the first byte picks the message type (or, 6 and up, a type name from the
//! rest of the input up to a NUL), the rest is decoded. Decoding must return a value or an
//! error, never panic; a decoded message must hold no more elements than the input has
//! bytes (no allocation beyond the input's size), and must re-encode to bytes that decode
//! back to the same bytes (encode is injective, so this is bitwise decode(encode(m)) == m,
//! NaNs included).
#![no_main]

use libfuzzer_sys::fuzz_target;
use rz_msgs::AnyMessage;

fn elements(m: &AnyMessage) -> usize {
    let h = m.header().frame_id.len();
    h + match m {
        AnyMessage::Observation(o) => o.data.len(),
        AnyMessage::Action(a) => a.continuous.len() + a.discrete.len(),
        AnyMessage::PerturbationInfo(p) => {
            p.mode.len() + p.eps_unit.len() + p.clean.len() + p.perturbed.len()
        }
        AnyMessage::SearchInfo(s) => {
            s.sampled_continuous.len() + s.sampled_discrete.len() + s.visit_policy.len()
        }
        AnyMessage::StepFeedback(_) | AnyMessage::AgentDiagnostics(_) => 0,
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    let (name, bytes): (String, &[u8]) = match AnyMessage::NAMES.get(usize::from(sel)) {
        Some(n) => ((*n).to_owned(), rest),
        None => {
            let cut = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
            let name = String::from_utf8_lossy(&rest[..cut]).into_owned();
            (name, rest.get(cut + 1..).unwrap_or(&[]))
        }
    };
    match AnyMessage::from_cdr(&name, bytes) {
        Ok(m) => {
            assert!(
                elements(&m) <= bytes.len(),
                "more elements than input bytes"
            );
            let once = m.to_cdr();
            let again = AnyMessage::from_cdr(&name, &once).expect("own encoding decodes");
            assert_eq!(again.to_cdr(), once, "re-encoding differs");
            assert_eq!(again.type_name(), m.type_name());
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});

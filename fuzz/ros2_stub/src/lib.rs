//! The one item of ros2-client that rz_node's names.rs mentions.

/// Stand-in for `ros2_client::Name`.
#[derive(Debug)]
pub struct Name;

impl Name {
    /// Accepts everything: the real parser is not under test here.
    pub fn parse(_name: &str) -> Result<Self, ()> {
        Ok(Self)
    }
}

//! (being written) The controller's configuration.
use serde::{Deserialize, Serialize};
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ControllerConfig {}
impl ControllerConfig {
    pub fn load(_p: &std::path::Path) -> anyhow::Result<Self> { Ok(Self::default()) }
}

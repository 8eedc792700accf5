//! The mission model, in one place: the scenario schema and its validation, the stand-in
//! jamming model of Sec. 8 (Eq. 40–45) and the cost functions and abstractions built on it
//! (Eq. 17, 32, Proposition 6).

pub mod costs;
pub mod generate;
pub mod jamming;
pub mod limits;
pub mod scenario;
mod validate;

pub use costs::{AgentState, Instance};
pub use jamming::JammingModel;
pub use scenario::{FieldError, Scenario, ScenarioError};

//! Typed errors of sheet-core: invalid scenes (naming the key and the value) and numerical
//! trouble during a run (naming the step, the time and the reason).

use thiserror::Error;

/// A scene specification that cannot be simulated.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("invalid scene: `{key}` = {value}: {why}")]
pub struct SceneError {
    /// Dotted key of the offending value, e.g. `sheet.e_g`.
    pub key: String,
    /// The value as given.
    pub value: String,
    /// What is wrong with it.
    pub why: String,
}

impl SceneError {
    /// An invalid numeric value.
    pub fn invalid(key: &str, value: f64, why: &str) -> SceneError {
        SceneError { key: key.to_string(), value: format!("{value}"), why: why.to_string() }
    }
    /// An invalid textual value.
    pub fn invalid_str(key: &str, value: &str, why: &str) -> SceneError {
        SceneError { key: key.to_string(), value: format!("{value:?}"), why: why.to_string() }
    }
}

/// Why a right-hand-side evaluation could not produce a usable derivative.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RhsError {
    /// A position, force or velocity is NaN or infinite.
    #[error("non-finite {what} at node {node}")]
    NonFinite {
        /// Which quantity (position, force, velocity).
        what: &'static str,
        /// The first offending node.
        node: usize,
    },
    /// A node reached or crossed the wall plane y = 0.
    #[error("node {node} crossed the wall (y = {y:e})")]
    WallPenetration {
        /// The node.
        node: usize,
        /// Its wall-normal coordinate.
        y: f64,
    },
    /// A node moves implausibly fast: the step is unstable.
    #[error("blow-up: node {node} moves at speed {speed:e}, beyond any physical settling speed (the step is likely above the stability limit)")]
    BlowUp {
        /// The node.
        node: usize,
        /// Its speed.
        speed: f64,
    },
    /// A triangle collapsed or inverted (det C <= 0).
    #[error("triangle {triangle} degenerated (det C = {det_c:e})")]
    DegenerateTriangle {
        /// The triangle.
        triangle: usize,
        /// det of its right Cauchy-Green tensor.
        det_c: f64,
    },
}

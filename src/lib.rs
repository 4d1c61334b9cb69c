//! riskshare: risk-aware safe control for decentralized multi-agent systems with dynamic
//! responsibility allocation.
#![warn(missing_docs)]

pub mod bag;
pub mod model;
pub mod msgs;
pub mod risk;

//! riskshare: risk-aware safe control for decentralized multi-agent systems with dynamic
//! responsibility allocation.
//!
//! The pure core ([`risk`], [`qp`], [`controller`], [`nominal`], [`world`],
//! [`metrics`], [`runner`]) decides, for one agent, a safe velocity from what that agent
//! observes; everything that touches the outside world (DDS, files, clocks) calls into it.
#![warn(missing_docs)]

pub mod bag;
pub mod cli;
pub mod controller;
pub mod episode;
pub mod experiment;
pub mod markers;
pub mod metrics;
pub mod model;
pub mod msgs;
pub mod neighbours;
pub mod nominal;
pub mod orca;
pub mod qp;
pub mod report;
pub mod risk;
pub mod ros;
pub mod runner;
pub mod scenario;
pub mod snapshot;
pub mod topics;
pub mod validate;
pub mod world;

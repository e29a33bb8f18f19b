//! The speed-versus-accuracy study: error metrics of resolution variants against references.
//!
//! A study runs one scene at several resolutions (particle spacing `l0`, grid cell size) as
//! engine variants, then compares every variant with references:
//! - the finest variant (the one at the smallest value of every swept resolution parameter),
//!   for the surge front ([`front`]), the maximum heights `H_n(a)` of eq. 4 and the signed
//!   distance field at the cross-section ([`metrics`]);
//! - for the dam break, the experiment of Martin & Moyce (1952) and Ritter's dry-bed solution
//!   ([`reference`](mod@reference)).
//!
//! From errors at several resolutions, [`metrics::observed_order`] estimates the convergence
//! order and [`metrics::pareto`] picks the variants no other variant beats in both error and
//! cost. Everything here is a pure function of the outputs it is given; wall times are joined
//! in by the `compare` stage when it writes its table.

pub mod compare;
pub mod front;
pub mod interp;
pub mod metrics;
pub mod plots;
pub mod reference;
pub mod table;

pub use metrics::CompareError;
pub use table::{Comparison, ErrorColumn, Order, Row};

//! # wamdata-mixture — curated manifest → mixture plan
//!
//! The pure planner of SPEC §5, [`plan`]: frame-share targets per source type (the OpenWAM-α
//! recipe by default: human 30%, sim 30%, real 40% split among the real sources in proportion to
//! their curated valid frames), the total budget, per-source hour budgets, water-filling of each
//! source's budget across its sub-datasets ([`waterfill`]), and seeded whole-episode subsampling.
//!
//! [`check_plan`] checks a plan read back from disk against its curated manifest (every planned
//! episode kept there, every planned segment inside a kept one) before shards are written.
//!
//! It does no I/O, reads no clock and takes its randomness as the recipe's explicit seed: the same
//! curated rows (in any order) and recipe give the same plan, byte for byte once written.

pub mod check;
pub mod planner;
pub mod recipe;
pub mod waterfill;

pub use check::{PlanCheckError, check_plan};
pub use planner::{Plan, PlanError, plan};
pub use recipe::{BudgetConfig, OnInfeasible, Recipe};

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
//! The planner does no I/O, reads no clock and takes its randomness as the recipe's explicit
//! seed: the same curated rows (in any order) and recipe give the same plan, byte for byte once
//! written. The I/O of the stage — reading the curated manifest and the recipe file, writing the
//! plan directory — is [`run`] ([`stage`]), the entry point of `wamdata mix`.

pub mod check;
pub mod planner;
pub mod recipe;
pub mod stage;
pub mod waterfill;

pub use check::{PlanCheckError, check_plan};
pub use planner::{Plan, PlanError, plan};
pub use recipe::{BudgetConfig, OnInfeasible, Recipe, RecipeError};
pub use stage::{MixError, MixRequest, MixSummary, run};

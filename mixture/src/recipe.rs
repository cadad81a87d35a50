//! The mixture recipe (TOML). The built-in default is the OpenWAM-α recipe (SPEC §5):
//!
//! ```toml
//! name = "openwam-alpha"
//! seed = 0
//!
//! [shares]            # frame shares per source type; inside a type, sources split in
//! human = 0.30        # proportion to their curated valid frames
//! sim = 0.30
//! real = 0.40
//!
//! [budget]
//! kind = "max"        # "max": the largest total the supply allows under the shares;
//!                     # "frames" or "hours" with `value`
//! on_infeasible = "error"   # or "adjust" (documented fallback, reported in plan.json)
//!
//! [coverage]          # task coverage per source, for the data table (SPEC §2)
//! egocentric = "in-the-wild manipulation"
//! agibot = "bimanual, mobile, dexterous"
//! robocoin = "bimanual, mobile, dexterous"
//! droid = "single-arm"
//! interndata = "single-arm, bimanual"
//! ```

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use wamdata_manifests::clip::ClipGeometry;

/// Frame shares per source type.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shares {
    /// Egocentric human video.
    pub human: f64,
    /// Simulation.
    pub sim: f64,
    /// Real robots.
    pub real: f64,
}

/// How the total budget is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BudgetConfig {
    /// The largest total such that every type's share is met from its supply.
    Max {
        /// What to do when a type with a share has no supply.
        #[serde(default)]
        on_infeasible: OnInfeasible,
    },
    /// A total in frames (at each source's target fps).
    Frames {
        /// Frames.
        value: f64,
        /// What to do when the supply cannot meet the shares of this total.
        #[serde(default)]
        on_infeasible: OnInfeasible,
    },
    /// A total in hours: the frame total whose per-source hours add up to `value`.
    Hours {
        /// Hours.
        value: f64,
        /// What to do when the supply cannot meet the shares of this total.
        #[serde(default)]
        on_infeasible: OnInfeasible,
    },
}

/// What the planner does when the supply cannot meet the recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnInfeasible {
    /// Refuse with a message naming the short type (the default: never a silent skew).
    #[default]
    Error,
    /// Keep the shares exact by lowering the total to the largest feasible one; a type with a share
    /// but no supply at all is dropped and the other shares are renormalised. Every adjustment is
    /// listed in `plan.json` `warnings` and printed.
    Adjust,
}

impl OnInfeasible {
    /// The policy of a budget.
    pub fn of(b: &BudgetConfig) -> OnInfeasible {
        match *b {
            BudgetConfig::Max { on_infeasible }
            | BudgetConfig::Frames { on_infeasible, .. }
            | BudgetConfig::Hours { on_infeasible, .. } => on_infeasible,
        }
    }
}

/// A mixture recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// Name recorded in the plan.
    pub name: String,
    /// Seed of the whole-episode subsampling.
    pub seed: u64,
    /// Frame shares per type.
    pub shares: Shares,
    /// The total budget.
    pub budget: BudgetConfig,
    /// Clip geometry for the window counts (SPEC §6 default).
    #[serde(default)]
    pub geometry: ClipGeometry,
    /// Task coverage per source name, shown in the data table (free text).
    #[serde(default)]
    pub coverage: BTreeMap<String, String>,
}

impl Default for Recipe {
    /// The OpenWAM-α recipe.
    fn default() -> Self {
        Recipe {
            name: "openwam-alpha".into(),
            seed: 0,
            shares: Shares {
                human: 0.30,
                sim: 0.30,
                real: 0.40,
            },
            budget: BudgetConfig::Max {
                on_infeasible: OnInfeasible::Error,
            },
            geometry: ClipGeometry::default(),
            coverage: [
                ("egocentric", "in-the-wild manipulation"),
                ("agibot", "bimanual, mobile, dexterous"),
                ("robocoin", "bimanual, mobile, dexterous"),
                ("droid", "single-arm"),
                ("interndata", "single-arm, bimanual"),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
        }
    }
}

/// What is wrong with a recipe.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecipeError {
    /// Not TOML, an unknown key or a value of the wrong type.
    #[error(transparent)]
    Toml(#[from] toml::de::Error),
    /// A share that is negative or not a number.
    #[error("shares.{name} must be a number ≥ 0, got {value}")]
    Share {
        /// `human`, `sim` or `real`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The shares do not sum to 1.
    #[error("shares must sum to 1, they sum to {0}")]
    ShareSum(f64),
    /// A frames or hours budget that is not a positive number.
    #[error("budget.value must be a positive number, got {0}")]
    Budget(f64),
    /// The clip geometry is invalid (`ClipGeometry::validate`'s message).
    #[error(transparent)]
    Geometry(wamdata_manifests::table::InvalidRecord),
}

impl Recipe {
    /// Parses a TOML recipe (unknown keys are errors) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Recipe, RecipeError> {
        let r: Recipe = toml::from_str(text)?;
        r.validate()?;
        Ok(r)
    }

    /// Checks shares (non-negative, summing to 1), the budget value and the geometry.
    pub fn validate(&self) -> Result<(), RecipeError> {
        let s = self.shares;
        for (name, v) in [("human", s.human), ("sim", s.sim), ("real", s.real)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RecipeError::Share { name, value: v });
            }
        }
        let sum = s.human + s.sim + s.real;
        if (sum - 1.0).abs() > 1e-9 {
            return Err(RecipeError::ShareSum(sum));
        }
        match self.budget {
            BudgetConfig::Frames { value, .. } | BudgetConfig::Hours { value, .. }
                if !(value.is_finite() && value > 0.0) =>
            {
                return Err(RecipeError::Budget(value));
            }
            _ => {}
        }
        self.geometry.validate().map_err(RecipeError::Geometry)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_documented_toml() {
        let doc = DOC_EXAMPLE;
        let r = Recipe::from_toml_str(doc).unwrap();
        assert_eq!(r, Recipe::default());
        assert!(Recipe::from_toml_str("name = \"x\"\nseed = 1\ncolour = 2\n").is_err());
        let bad = doc.replace("real = 0.40", "real = 0.50");
        assert!(
            Recipe::from_toml_str(&bad)
                .unwrap_err()
                .to_string()
                .contains("sum to 1")
        );
    }

    /// The recipe of the module docs, as text (kept in sync by a test).
    const DOC_EXAMPLE: &str = r#"
    name = "openwam-alpha"
    seed = 0

    [shares]
    human = 0.30
    sim = 0.30
    real = 0.40

    [budget]
    kind = "max"
    on_infeasible = "error"

    [coverage]
    egocentric = "in-the-wild manipulation"
    agibot = "bimanual, mobile, dexterous"
    robocoin = "bimanual, mobile, dexterous"
    droid = "single-arm"
    interndata = "single-arm, bimanual"
    "#;
}

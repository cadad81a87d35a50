//! Water-filling (SPEC §5): a budget split in equal shares across claimants; a claimant whose
//! supply is below the common level keeps all it has, and the surplus flows to the others until
//! none is left or every claimant is saturated.

/// Splits `budget` across `supplies` (same unit, e.g. hours). Returns the allotments in input
/// order. Properties: no allotment exceeds its supply; the allotments sum to
/// `min(budget, Σ supply)`; every unsaturated claimant gets the same amount (the level), which is
/// at least every saturated claimant's supply.
pub fn waterfill(supplies: &[f64], budget: f64) -> Vec<f64> {
    let budget = budget.max(0.0);
    let total: f64 = supplies.iter().sum();
    if total <= budget {
        return supplies.to_vec();
    }
    let mut order: Vec<usize> = (0..supplies.len()).collect();
    order.sort_by(|&a, &b| supplies[a].total_cmp(&supplies[b]).then(a.cmp(&b)));
    let mut out = vec![0.0; supplies.len()];
    let mut remaining = budget;
    for (k, &i) in order.iter().enumerate() {
        let left = (order.len() - k) as f64;
        let level = remaining / left;
        if supplies[i] <= level {
            out[i] = supplies[i];
            remaining -= supplies[i];
        } else {
            for &j in &order[k..] {
                out[j] = level;
            }
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn examples() {
        assert_eq!(waterfill(&[1.0, 10.0, 10.0], 9.0), vec![1.0, 4.0, 4.0]);
        assert_eq!(waterfill(&[1.0, 2.0], 9.0), vec![1.0, 2.0]);
        assert_eq!(waterfill(&[5.0, 5.0], 4.0), vec![2.0, 2.0]);
        assert_eq!(waterfill(&[], 4.0), Vec::<f64>::new());
        assert_eq!(waterfill(&[3.0, 0.0], 2.0), vec![2.0, 0.0]);
    }

    proptest! {
        #[test]
        fn invariants(supplies in prop::collection::vec(0.0f64..100.0, 1..40), budget in 0.0f64..2000.0) {
            let out = waterfill(&supplies, budget);
            let total: f64 = supplies.iter().sum();
            let sum: f64 = out.iter().sum();
            prop_assert!((sum - budget.min(total)).abs() < 1e-9 * (1.0 + total));
            for (a, s) in out.iter().zip(&supplies) {
                prop_assert!(*a <= s + 1e-12);
            }
            let unsaturated: Vec<f64> = out.iter().zip(&supplies).filter(|(a, s)| **a < **s - 1e-9).map(|(a, _)| *a).collect();
            if let Some(level) = unsaturated.first() {
                for a in &unsaturated { prop_assert!((a - level).abs() < 1e-9); }
                for (a, s) in out.iter().zip(&supplies) {
                    if (a - s).abs() <= 1e-9 { prop_assert!(*s <= level + 1e-9); }
                }
            }
        }
    }
}

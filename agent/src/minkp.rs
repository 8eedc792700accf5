//! The 0/1 minimisation knapsack problem (MinKP, Definition 2 in Appendix 10.2) and the
//! MinGreedy heuristic the paper uses for eligibility in Eq. 33.
//!
//! MinGreedy (Gens & Levner; analysed by Csirik, Frenk, Labbé & Zhang, Acta Cybernetica 10,
//! 1991): sort the items by cost/value; scan them; when adding an item would reach the
//! requirement R, record "current set + item" as a candidate without adding the item;
//! otherwise add it. Return the cheapest candidate. Its worst-case ratio is 2.
//!
//! When the items cannot cover R at all (Σ v < R) every item is needed, so every item is
//! selected: this is what makes Remark 1 hold.

/// An item of a MinKP instance. Items with non-positive value never help and are never
/// selected by [`min_greedy`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    pub value: f64,
    pub cost: f64,
}

/// Result of MinGreedy.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Selected item indices, ascending.
    pub items: Vec<usize>,
    pub cost: f64,
    /// False when the items cannot cover the requirement (then every useful item is taken).
    pub covers: bool,
}

/// Orders items by cost/value, ties by index: the scan order of MinGreedy.
pub fn ratio_order(items: &[Item]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..items.len()).filter(|&k| items[k].value > 0.0).collect();
    idx.sort_by(|&a, &b| {
        let (ia, ib) = (&items[a], &items[b]);
        // cost_a / value_a vs cost_b / value_b without division (values > 0).
        (ia.cost * ib.value)
            .total_cmp(&(ib.cost * ia.value))
            .then(a.cmp(&b))
    });
    idx
}

/// MinGreedy on `items` with requirement `req`.
pub fn min_greedy(items: &[Item], req: f64) -> Selection {
    let order = ratio_order(items);
    let total: f64 = order.iter().map(|&k| items[k].value).sum();
    if req <= 0.0 {
        return Selection {
            items: vec![],
            cost: 0.0,
            covers: true,
        };
    }
    if total < req {
        let mut all = order.clone();
        all.sort_unstable();
        let cost = all.iter().map(|&k| items[k].cost).sum();
        return Selection {
            items: all,
            cost,
            covers: false,
        };
    }
    let mut added: Vec<usize> = Vec::new();
    let (mut sum_v, mut sum_c) = (0.0, 0.0);
    let mut best: Option<(f64, usize, usize)> = None; // (cost, added.len() then, closing item)
    for &k in &order {
        let it = items[k];
        if sum_v + it.value >= req {
            let cand = sum_c + it.cost;
            if best.is_none_or(|(b, _, _)| cand < b) {
                best = Some((cand, added.len(), k));
            }
        } else {
            sum_v += it.value;
            sum_c += it.cost;
            added.push(k);
        }
    }
    // A candidate exists because total ≥ req (see module docs).
    let (cost, n, closing) = best.unwrap_or((sum_c, added.len(), usize::MAX));
    let mut sel: Vec<usize> = added[..n].to_vec();
    if closing != usize::MAX {
        sel.push(closing);
    }
    sel.sort_unstable();
    Selection {
        items: sel,
        cost,
        covers: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn takes_everything_when_it_cannot_cover() {
        let items = [
            Item {
                value: 1.0,
                cost: 1.0,
            },
            Item {
                value: 2.0,
                cost: 1.0,
            },
            Item {
                value: -1.0,
                cost: 0.0,
            },
        ];
        let s = min_greedy(&items, 10.0);
        assert!(!s.covers);
        assert_eq!(s.items, vec![0, 1]);
    }

    #[test]
    fn records_the_closing_candidate() {
        // Ratios: a 0.5, b 0.6, c 2.0. R = 10: a (5) added; b (5) would reach 10 -> candidate
        // {a,b} cost 5.5; c (value 20) reaches -> candidate {a,c} cost 42.5. Best {a,b}.
        let items = [
            Item {
                value: 5.0,
                cost: 2.5,
            },
            Item {
                value: 5.0,
                cost: 3.0,
            },
            Item {
                value: 20.0,
                cost: 40.0,
            },
        ];
        let s = min_greedy(&items, 10.0);
        assert_eq!(s.items, vec![0, 1]);
        assert!((s.cost - 5.5).abs() < 1e-12);
    }
}

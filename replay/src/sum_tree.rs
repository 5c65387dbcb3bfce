//! A sum tree over a fixed number of leaves: O(log n) update and prefix-sum search, O(1) total.
//! The prioritized sampler keeps one leaf per storage slot.

/// Binary tree of partial sums in one array: node i has children 2i and 2i + 1, leaves start at
/// `leaves` (a power of two), node 1 is the root.
#[derive(Clone, Debug)]
pub struct SumTree {
    leaves: usize,
    nodes: Vec<f64>,
}

impl SumTree {
    /// A tree of `n` zero leaves.
    pub fn new(n: usize) -> Self {
        let leaves = n.max(1).next_power_of_two();
        Self {
            leaves,
            nodes: vec![0.0; 2 * leaves],
        }
    }

    /// Sum of all leaves.
    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// Leaf `i`'s value.
    pub fn get(&self, i: usize) -> f64 {
        self.nodes[self.leaves + i]
    }

    /// Sets leaf `i` to `value` (≥ 0) and repairs the sums above it. O(log n).
    pub fn set(&mut self, i: usize, value: f64) {
        let mut node = self.leaves + i;
        self.nodes[node] = value;
        while node > 1 {
            node /= 2;
            self.nodes[node] = self.nodes[2 * node] + self.nodes[2 * node + 1];
        }
    }

    /// The leaf whose prefix-sum interval contains `mass` ∈ [0, total): the first i with
    /// Σ_{j ≤ i} leaf_j > mass. Zero leaves are never returned while the total is positive.
    /// O(log n).
    pub fn find(&self, mut mass: f64) -> usize {
        let mut node = 1;
        while node < self.leaves {
            let left = self.nodes[2 * node];
            if mass < left || self.nodes[2 * node + 1] <= 0.0 {
                node *= 2;
            } else {
                mass -= left;
                node = 2 * node + 1;
            }
        }
        // Rounding can walk onto an empty leaf at the very end: step back to a live one.
        let mut leaf = node - self.leaves;
        while self.get(leaf) <= 0.0 && leaf > 0 {
            leaf -= 1;
        }
        leaf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn totals_and_search_follow_the_leaves() {
        let mut t = SumTree::new(5);
        for (i, v) in [1.0, 0.0, 3.0, 2.0, 4.0].into_iter().enumerate() {
            t.set(i, v);
        }
        assert_eq!(t.total(), 10.0);
        // Prefix sums: [0,1) → 0, [1,4) → 2, [4,6) → 3, [6,10) → 4; leaf 1 is empty.
        let cases = [
            (0.0, 0),
            (0.99, 0),
            (1.0, 2),
            (3.99, 2),
            (4.0, 3),
            (5.5, 3),
            (6.0, 4),
            (9.99, 4),
        ];
        for (mass, leaf) in cases {
            assert_eq!(t.find(mass), leaf, "mass {mass}");
        }
        t.set(2, 0.5);
        assert_eq!(t.total(), 7.5);
        assert_eq!(t.find(1.2), 2);
        assert_eq!(t.find(1.6), 3);
    }
}

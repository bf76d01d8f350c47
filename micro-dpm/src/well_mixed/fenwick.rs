//! A Fenwick (binary indexed) tree of integer weights with prefix search,
//! for drawing a class in proportion to its count or volume in O(log K).

#[derive(serde::Serialize, serde::Deserialize, Debug, Clone)]
pub struct Fenwick {
    tree: Vec<u64>,
    top_bit: usize,
}

impl Fenwick {
    /// Weights at positions 1..=n, all zero.
    pub fn new(n: usize) -> Self {
        let top_bit = if n == 0 {
            0
        } else {
            1 << (usize::BITS - 1 - n.leading_zeros())
        };
        Fenwick {
            tree: vec![0; n + 1],
            top_bit,
        }
    }

    pub fn add(&mut self, mut i: usize, delta: i64) {
        while i < self.tree.len() {
            self.tree[i] = self.tree[i].wrapping_add_signed(delta);
            i += i & i.wrapping_neg();
        }
    }

    /// Σ weights[1..=i].
    pub fn prefix(&self, mut i: usize) -> u64 {
        let mut s = 0;
        while i > 0 {
            s += self.tree[i];
            i -= i & i.wrapping_neg();
        }
        s
    }

    /// The smallest position i with prefix(i) > r; r must be < the total.
    pub fn find(&self, mut r: u64) -> usize {
        let mut pos = 0;
        let mut step = self.top_bit;
        while step > 0 {
            let next = pos + step;
            if next < self.tree.len() && self.tree[next] <= r {
                pos = next;
                r -= self.tree[next];
            }
            step >>= 1;
        }
        pos + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn find_inverts_prefix_sums() {
        let w = [0u64, 3, 0, 5, 1, 0, 0, 2, 7];
        let mut f = Fenwick::new(w.len() - 1);
        for (i, &x) in w.iter().enumerate().skip(1) {
            f.add(i, x as i64);
        }
        let total: u64 = w.iter().sum();
        assert_eq!(f.prefix(8), total);
        let mut expect = vec![];
        for (i, &x) in w.iter().enumerate() {
            expect.extend(std::iter::repeat_n(i, x as usize));
        }
        for r in 0..total {
            assert_eq!(f.find(r), expect[r as usize], "r = {r}");
        }
        f.add(4, -1);
        assert_eq!(f.prefix(4), 8);
    }
}

//! `CdfaBatch::from_arrays` on buffers decoded from the fuzzer's bytes: raw integers, or rows
//! laid out as the batch pads them (random DFAs, canonical or not, in any order) with a few
//! bytes overwritten. Either a clear `Error::Invalid`, or a batch whose conjunctions are
//! canonical, equal to `Cdfa::new` of each input row's conjuncts, and kept as they are when
//! read back (`from_arrays` of its own buffers is itself).
#![no_main]

use libfuzzer_sys::fuzz_target;
use rad_core::dfa::batch::{self, Shape};
use rad_core::dfa::cdfa::{Cdfa, CdfaBatch, CdfaShape};
use rad_core::dfa::Dfa;
use rad_core::Error;
use rad_core_fuzz::Bytes;

/// The four buffers of a batch.
type Arrays = (Vec<u8>, Vec<bool>, Vec<i64>, Vec<i64>);

/// Buffers of `shape`'s size, every value drawn from the bytes.
fn raw(b: &mut Bytes<'_>, shape: CdfaShape) -> Arrays {
    let (c, s, k) = (shape.max_conjuncts, shape.max_states, shape.n_tokens);
    let rows = shape.batch * c;
    let t = (0..rows * s * k).map(|_| b.next() % 8).collect();
    let a = (0..rows * s).map(|_| b.bit()).collect();
    let n = (0..rows).map(|_| i64::from(b.next() as i8) % 8).collect();
    let nc = (0..shape.batch)
        .map(|_| i64::from(b.next() as i8) % 6)
        .collect();
    (t, a, n, nc)
}

/// Rows in the padded layout: each used row a random DFA of at most `s` states with accepting
/// sinks (or its minimal form), unused rows the DFA accepting everything.
fn laid_out(b: &mut Bytes<'_>, shape: CdfaShape) -> Arrays {
    let (c, s, k) = (shape.max_conjuncts, shape.max_states, shape.n_tokens);
    let (mut t, mut a, mut n, mut nc) = (vec![], vec![], vec![], vec![]);
    for _ in 0..shape.batch {
        let m = b.range(0, c);
        for j in 0..c {
            let d = if j < m {
                let ns = b.range(1, s);
                let table = (0..ns * k)
                    .map(|_| u32::from(b.next()) % ns as u32)
                    .collect();
                let acc = (0..ns).map(|_| b.next() % 3 == 0).collect();
                let mut d = Dfa::new(k, table, acc, 0).expect("a valid table");
                d.make_accepting_sinks();
                if b.bit() {
                    d.minimize()
                } else {
                    d
                }
            } else {
                Dfa::trivial(k, true)
            };
            for q in 0..s {
                for x in 0..k {
                    let to = if q < d.n_states() {
                        d.next_state(q, x)
                    } else {
                        q
                    };
                    t.push(to as u8);
                }
                a.push(q < d.n_states() && d.accepting()[q]);
            }
            n.push(d.n_states() as i64);
        }
        nc.push(m as i64);
    }
    (t, a, n, nc)
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let shape = CdfaShape {
        batch: b.range(1, 3),
        max_conjuncts: b.range(1, 3),
        max_states: b.range(1, 5),
        n_tokens: b.range(1, 3),
    };
    let (c, s, k) = (shape.max_conjuncts, shape.max_states, shape.n_tokens);
    let (mut t, mut a, mut n, mut nc) = if b.bit() {
        laid_out(&mut b, shape)
    } else {
        raw(&mut b, shape)
    };
    for _ in 0..b.range(0, 2) {
        // A few overwritten values, so that inputs near valid ones are tried too.
        let (what, at, value) = (b.next() % 4, usize::from(b.next()), b.next());
        let (lt, la, ln, lc) = (t.len(), a.len(), n.len(), nc.len());
        match what {
            0 => t[at % lt] = value % 8,
            1 => a[at % la] ^= true,
            2 => n[at % ln] = i64::from(value % 7),
            _ => nc[at % lc] = i64::from(value % 5),
        }
    }
    let batch = match CdfaBatch::from_arrays(shape, &t, &a, &n, &nc) {
        Ok(batch) => batch,
        Err(Error::Invalid { arg, msg }) => {
            assert!(!msg.is_empty(), "{arg}: an error says what is wrong");
            return;
        }
        Err(e) => panic!("only Error::Invalid is expected, got {e:?}"),
    };
    let one = Shape {
        batch: 1,
        max_states: s,
        n_tokens: k,
    };
    for i in 0..shape.batch {
        let conjuncts = (0..nc[i] as usize)
            .map(|j| {
                let r = i * c + j;
                batch::get(one, &t[r * s * k..], &a[r * s..], &n[r..=r], 0).expect("a valid row")
            })
            .collect();
        let want = Cdfa::new(k, conjuncts).expect("the batch's alphabet");
        let got = batch.get(i).expect("in range");
        assert!(
            got.conjuncts().iter().all(Dfa::is_canonical),
            "canonical rows"
        );
        assert_eq!(got, want, "conjunction {i} is Cdfa::new of its rows");
    }
    let (t2, a2, n2, nc2) = batch.buffers();
    let again = CdfaBatch::from_arrays(shape, t2, a2, n2, nc2).expect("its own buffers are valid");
    assert_eq!(again.buffers(), batch.buffers(), "idempotent");
});

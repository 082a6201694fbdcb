//! Runs the shared corpus `tests/data/dfa_cases.toml` against the core.

use rad_core::dfa::ops;
use rad_core::dfa::Dfa;
use toml::{Table, Value};

const CASES: &str = include_str!("../../../tests/data/dfa_cases.toml");

fn ints(v: &Value) -> Vec<i64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_integer().unwrap())
        .collect()
}

fn words(v: &Value) -> Vec<Vec<i64>> {
    v.as_array().unwrap().iter().map(ints).collect()
}

fn bools(v: &Value) -> Vec<bool> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_bool().unwrap())
        .collect()
}

fn table(v: &Value) -> (usize, Vec<u32>) {
    let rows = words(v);
    let k = rows[0].len();
    (k, rows.concat().into_iter().map(|x| x as u32).collect())
}

fn dfa(t: &Value, acc: &Value, start: &Value) -> Dfa {
    let (k, t) = table(t);
    Dfa::new(k, t, bools(acc), start.as_integer().unwrap() as usize).unwrap()
}

fn optional_word(v: &Value) -> Option<Vec<i64>> {
    if v.as_str() == Some("none") {
        None
    } else {
        Some(ints(v))
    }
}

#[test]
fn corpus_cases() {
    let corpus: Table = CASES.parse().unwrap();
    let cases = corpus["case"].as_array().unwrap();
    assert!(cases.len() >= 5);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let d = dfa(&c["transitions"], &c["accepting"], &c["start"]);
        d.check_sinks().unwrap_or_else(|e| panic!("{name}: {e}"));
        let m = d.minimize();
        let (_, want) = table(&c["canonical_transitions"]);
        assert_eq!(m.transitions(), &want[..], "{name}: canonical table");
        assert_eq!(
            m.accepting(),
            &bools(&c["canonical_accepting"])[..],
            "{name}"
        );
        for w in words(&c["accepts"]) {
            assert!(d.accepts(&w).unwrap(), "{name}: should accept {w:?}");
            assert!(
                m.accepts(&w).unwrap(),
                "{name}: minimal should accept {w:?}"
            );
        }
        for w in words(&c["rejects"]) {
            assert!(!d.accepts(&w).unwrap(), "{name}: should reject {w:?}");
        }
        assert_eq!(
            i64::from(d.reward(false)),
            c["reward"].as_integer().unwrap(),
            "{name}"
        );
        assert_eq!(
            ops::shortest_accepting_word(&d),
            optional_word(&c["shortest_accepting_word"]),
            "{name}"
        );
    }
}

#[test]
fn corpus_pairs() {
    let corpus: Table = CASES.parse().unwrap();
    for p in corpus["pair"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        let side = |s: &str| dfa(&p[s]["transitions"], &p[s]["accepting"], &p[s]["start"]);
        let (l, r) = (side("left"), side("right"));
        let bisimilar = p["bisimilar"].as_bool().unwrap();
        assert_eq!(ops::is_bisimilar(&l, &r), bisimilar, "{name}");
        assert_eq!(l.minimize() == r.minimize(), bisimilar, "{name}");
        assert_eq!(
            ops::shortest_distinguishing_word(&l, &r).unwrap(),
            optional_word(&p["distinguishing_word"]),
            "{name}"
        );
    }
}

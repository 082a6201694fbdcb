//! `Dfa::from_table`, the checks behind `DFA(...)` and `DFA.from_dict`: any integers, any
//! lengths, any start must give a DFA or an error, never a panic; a DFA it builds is valid and
//! honours the sink options.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rad_core::dfa::Dfa;

fuzz_target!(|data: &[u8]| {
    let Some((&head, rest)) = data.split_first() else {
        return;
    };
    let k = usize::from(head & 7); // 0 (an error) ..= 7 tokens
    let sink = head & 0x40 != 0;
    let require = head & 0x80 != 0;
    let Some((&n_acc, rest)) = rest.split_first() else {
        return;
    };
    let (acc_bytes, rest) = rest.split_at(usize::from(n_acc % 64).min(rest.len()));
    let accepting: Vec<bool> = acc_bytes.iter().map(|b| b & 1 == 1).collect();
    let mut ints = rest
        .chunks(2)
        .map(|c| i64::from(i16::from_le_bytes([c[0], *c.get(1).unwrap_or(&0)])));
    let start = ints.next().unwrap_or(0);
    let table: Vec<i64> = ints.collect();
    match Dfa::from_table(k, &table, accepting.clone(), start, sink, require) {
        Ok(d) => {
            assert_eq!(d.n_tokens(), k);
            assert_eq!(d.n_states(), accepting.len());
            assert_eq!(d.start() as i64, start);
            assert!(d.transitions().iter().all(|&t| (t as usize) < d.n_states()));
            if sink || require {
                assert!(d.accepting_are_sinks());
            }
            let m = d.minimize();
            assert_eq!(m.minimize(), m);
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
});

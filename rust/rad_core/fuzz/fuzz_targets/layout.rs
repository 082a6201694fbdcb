//! The layout parser (`rad_core::grid::layout`): any text gives a layout or an error naming
//! where it went wrong, never a panic; a parsed layout is self-consistent.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rad_core::grid::layout::Layout;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Layout::parse(text) {
        Ok(l) => {
            let (h, w) = (l.height(), l.width());
            assert!(h > 0 && w > 0);
            assert_eq!(l.walls().len(), h * w);
            for k in 0..l.n_tokens() {
                for &c in l.token_cells(k) {
                    assert_eq!(l.token_at(c), Some(k));
                }
            }
            for b in 0..l.n_buttons() {
                for &c in l.button_cells(b) {
                    assert_eq!(l.button_at(c), Some(b));
                }
            }
            assert_eq!(l.agents().len(), l.n_agents());
        }
        Err(e) => assert!(e.to_string().starts_with("layout")),
    }
});

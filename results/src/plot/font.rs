//! The embedded font: DejaVu Sans (Bitstream Vera licence, see
//! `results/assets/LICENSE-DejaVu.txt`), registered with plotters as
//! `sans-serif` so figures have text on a machine without fonts.

use std::sync::Once;

/// DejaVu Sans, the TTF file.
pub static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// The family name figures use.
pub const FAMILY: &str = "sans-serif";

/// Register the font once per process.
pub fn ensure() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [
            plotters::style::FontStyle::Normal,
            plotters::style::FontStyle::Bold,
        ] {
            // The bytes are a valid TTF (checked by a test); a failure
            // would only leave text out, never stop a report.
            let _ = plotters::style::register_font(FAMILY, style, DEJAVU_SANS);
        }
    });
}

//! PDF figures: the SVG of a figure converted by `svg2pdf` (usvg parses
//! it, text is laid out with the embedded DejaVu Sans and embedded as a
//! subset, so the PDF needs no system font). plotters has no PDF backend;
//! the choice is explained in docs/reports.md.

use super::font::DEJAVU_SANS;

/// The PDF of an SVG document drawn by [`super::panel`].
pub fn from_svg(svg: &str) -> Result<Vec<u8>, String> {
    let mut opt = svg2pdf::usvg::Options::default();
    {
        let db = opt.fontdb_mut();
        db.load_font_data(DEJAVU_SANS.to_vec());
        db.set_sans_serif_family("DejaVu Sans");
    }
    let tree = svg2pdf::usvg::Tree::from_str(svg, &opt).map_err(|e| e.to_string())?;
    svg2pdf::to_pdf(
        &tree,
        svg2pdf::ConversionOptions::default(),
        svg2pdf::PageOptions::default(),
    )
    .map_err(|e| e.to_string())
}

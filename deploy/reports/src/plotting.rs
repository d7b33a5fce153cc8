//! Shared plotting set-up for the PNG figures (plotters' bitmap backend): the text font is the
//! DejaVu Sans shipped inside the `dejavu` crate, so no system font library is needed.

use plotters::style::FontStyle;
use std::sync::Once;

/// The font family every figure uses.
pub const FONT: &str = "sans-serif";

/// Registers DejaVu Sans as `FONT` (idempotent). Call before drawing any text.
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded files are valid OpenType, so registration cannot fail in practice; a
        // failure would only make text invisible, never crash a run.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Checks a PNG written by a figure: signature, size from the IHDR chunk. Used by tests.
pub fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    if bytes.len() < 24 || bytes[..8] != SIGNATURE || &bytes[12..16] != b"IHDR" {
        return None;
    }
    let w = u32::from_be_bytes(bytes[16..20].try_into().ok()?);
    let h = u32::from_be_bytes(bytes[20..24].try_into().ok()?);
    Some((w, h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::prelude::*;

    #[test]
    fn draws_text_with_the_embedded_font() {
        register_fonts();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.png");
        {
            let root = BitMapBackend::new(&path, (200, 100)).into_drawing_area();
            root.fill(&WHITE).unwrap();
            root.draw_text("resmon", &(FONT, 30).into_font().color(&BLACK), (10, 30)).unwrap();
            root.present().unwrap();
        }
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(png_size(&bytes), Some((200, 100)));
    }
}

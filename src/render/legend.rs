//! Legends drawn into a rendered image on the CPU: a colour bar with min / mid / max ticks
//! and numbers for scalars, swatches with class numbers for labels and masks.
//!
//! Text uses an embedded 5×7 bitmap font of digits and number signs only (no font file
//! to download or ship); the app draws its legends with egui instead.

use super::color::{Legend, MASK_OTHER, MASK_SELECTED};
use super::offscreen::Image;

/// 5×7 glyphs, one row per byte, bit 4 the leftmost column.
const fn glyph(c: char) -> Option<[u8; 7]> {
    Some(match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        'e' => [0x00, 0x00, 0x0E, 0x11, 0x1F, 0x10, 0x0E],
        ' ' => [0; 7],
        _ => return None,
    })
}

/// Pixel width of `text` at `scale` (6 columns per glyph, the last one blank).
#[must_use]
pub fn text_width(text: &str, scale: u32) -> u32 {
    6 * scale * text.chars().count() as u32
}

/// Draws `text` with its top-left corner at (x, y); characters without a glyph are left
/// blank.
pub fn draw_text(img: &mut Image, x: i64, y: i64, text: &str, scale: u32, color: [u8; 4]) {
    let s = i64::from(scale.max(1));
    for (k, c) in text.chars().enumerate() {
        let Some(rows) = glyph(c) else { continue };
        let gx = x + 6 * s * k as i64;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..5 {
                if bits & (0x10 >> col) != 0 {
                    fill(img, gx + col * s, y + r as i64 * s, s, s, color);
                }
            }
        }
    }
}

/// Fills a rectangle, clipped to the image.
pub fn fill(img: &mut Image, x: i64, y: i64, w: i64, h: i64, color: [u8; 4]) {
    let (iw, ih) = (i64::from(img.width), i64::from(img.height));
    for py in y.max(0)..(y + h).min(ih) {
        for px in x.max(0)..(x + w).min(iw) {
            img.set_pixel(px as u32, py as u32, color);
        }
    }
}

/// A legend tick for `v` on a bar spanning `span`: enough decimals for three significant
/// digits of the span (so all ticks share a precision), exponent form for very large or
/// small spans, trailing zeros trimmed.
#[must_use]
pub fn format_tick(v: f32, span: f32) -> String {
    if !v.is_finite() {
        return "-".to_owned();
    }
    let span = if span.is_finite() && span > 0.0 {
        span
    } else {
        v.abs().max(1.0)
    };
    if v.abs() < 1e-4 * span {
        return "0".to_owned();
    }
    let a = v.abs().max(span);
    if !(1e-3..1e4).contains(&a) {
        return format!("{v:.2e}");
    }
    let decimals = (2 - span.log10().floor() as i32).clamp(0, 6) as usize;
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    };
    if s == "-0" { "0".to_owned() } else { s }
}

const INK: [u8; 4] = [40, 40, 40, 255];
const FRAME: [u8; 4] = [90, 90, 90, 255];

/// Draws `legend` into `img`: a scalar bar at the right edge, or label swatches at the
/// top left. Sizes grow with the image (font scale = height / 360, at least 1).
pub fn draw_legend(img: &mut Image, legend: &Legend) {
    let scale = (img.height / 360).max(1);
    let s = i64::from(scale);
    let (w, h) = (i64::from(img.width), i64::from(img.height));
    let margin = 6 * s;
    match legend {
        Legend::Scalar { map, min, max } => {
            let bar_w = 8 * s;
            let bar_h = (h / 2).max(16);
            let x0 = w - margin - bar_w;
            let y0 = (h - bar_h) / 2;
            fill(img, x0 - 1, y0 - 1, bar_w + 2, bar_h + 2, FRAME);
            for i in 0..bar_h {
                let t = 1.0 - i as f32 / (bar_h - 1).max(1) as f32;
                let c = map.eval(t);
                fill(img, x0, y0 + i, bar_w, 1, [c[0], c[1], c[2], 255]);
            }
            let mid = 0.5 * (min + max);
            let span = max - min;
            for (value, y) in [(*max, y0), (mid, y0 + bar_h / 2), (*min, y0 + bar_h - 1)] {
                fill(img, x0 - 1 - 3 * s, y, 3 * s, s, FRAME);
                let text = format_tick(value, span);
                let tw = i64::from(text_width(&text, scale));
                draw_text(img, x0 - 2 - 4 * s - tw, y - 3 * s, &text, scale, INK);
            }
        }
        Legend::Labels(entries) => {
            let rows: Vec<([u8; 3], String)> = entries
                .iter()
                .map(|e| (e.color, e.value.to_string()))
                .collect();
            swatches(img, &rows, margin, scale);
        }
        Legend::Mask => {
            swatches(
                img,
                &[
                    (MASK_SELECTED, "1".to_owned()),
                    (MASK_OTHER, "0".to_owned()),
                ],
                margin,
                scale,
            );
        }
    }
}

fn swatches(img: &mut Image, rows: &[([u8; 3], String)], margin: i64, scale: u32) {
    let s = i64::from(scale);
    let size = 8 * s;
    for (i, (c, text)) in rows.iter().enumerate() {
        let y = margin + i as i64 * (size + 3 * s);
        fill(img, margin - 1, y - 1, size + 2, size + 2, FRAME);
        fill(img, margin, y, size, size, [c[0], c[1], c[2], 255]);
        draw_text(img, margin + size + 3 * s, y + s / 2, text, scale, INK);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_format_short() {
        assert_eq!(format_tick(0.0, 1.0), "0");
        assert_eq!(format_tick(0.123_456, 0.2), "0.123");
        assert_eq!(format_tick(0.123_456, 1.0), "0.12");
        assert_eq!(format_tick(-1.5, 3.0), "-1.5");
        assert_eq!(format_tick(250.0, 500.0), "250");
        assert_eq!(format_tick(12.345, 20.0), "12.3");
        assert_eq!(format_tick(123_456.0, 200_000.0), "1.23e5");
        assert_eq!(format_tick(0.000_12, 0.000_2), "1.20e-4");
        // A symmetric bar: the middle tick is exactly 0, the ends share a precision.
        assert_eq!(format_tick(-9.8e-7, 0.0992), "0");
        assert_eq!(format_tick(0.0496, 0.0992), "0.0496");
        assert_eq!(format_tick(-0.05, 0.0992), "-0.05");
        for s in ["0.123", "1.23e5", "-1.5"] {
            assert!(s.chars().all(|c| glyph(c).is_some()));
        }
    }

    #[test]
    fn scalar_bar_is_drawn_at_the_right() {
        let mut img = Image::filled(320, 240, [255; 4]);
        draw_legend(
            &mut img,
            &Legend::Scalar {
                map: super::super::color::ColorMap::Viridis,
                min: 0.0,
                max: 1.0,
            },
        );
        // Top of the bar is the map's max colour, bottom its min.
        let top = img.pixel(320 - 6 - 4, 60).unwrap();
        let bottom = img.pixel(320 - 6 - 4, 179).unwrap();
        let cmap = super::super::color::ColorMap::Viridis;
        assert_eq!(top[..3], cmap.eval(1.0));
        assert_eq!(bottom[..3], cmap.eval(0.0));
        // Digits were drawn left of the bar.
        let inked = (0..240)
            .flat_map(|y| (250..300).map(move |x| (x, y)))
            .filter(|&(x, y)| img.pixel(x, y) == Some(INK))
            .count();
        assert!(inked > 20);
    }
}

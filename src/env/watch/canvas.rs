//! A small raster canvas for pictures drawn by code: pixels are indices into one fixed
//! [`PALETTE`], so GIF frames need no colour quantization and tests can check exact colours.
//! Shapes: rectangles, outlines, discs, triangles and 5×7 bitmap text.

/// Named colours of every picture; the index is the pixel value.
pub mod colour {
    /// Page background.
    pub const BACKGROUND: u8 = 0;
    /// Text and outlines.
    pub const INK: u8 = 1;
    /// Grid lines.
    pub const GRID: u8 = 2;
    /// Walkable floor.
    pub const FLOOR: u8 = 3;
    /// Counters (Overcooked).
    pub const COUNTER: u8 = 4;
    /// Pots.
    pub const POT: u8 = 5;
    /// Onions.
    pub const ONION: u8 = 6;
    /// Plates, and white card backgrounds.
    pub const PLATE: u8 = 7;
    /// Soup.
    pub const SOUP: u8 = 8;
    /// Delivery spot; green Hanabi cards.
    pub const GREEN: u8 = 9;
    /// Seat 0 (STORM's red agent), red coins and cards, lives.
    pub const RED: u8 = 10;
    /// Seat 1 (STORM's blue agent), blue coins and cards, info tokens.
    pub const BLUE: u8 = 11;
    /// Zap beams.
    pub const ZAP: u8 = 12;
    /// Walls.
    pub const WALL: u8 = 13;
    /// Panels behind text.
    pub const PANEL: u8 = 14;
    /// Yellow Hanabi cards.
    pub const YELLOW: u8 = 15;
    /// Magenta Hanabi cards.
    pub const MAGENTA: u8 = 16;
    /// Card backs, spent tokens, frozen agents.
    pub const MUTED: u8 = 17;
    /// Light red (seat 0's hints, red coin outline).
    pub const DARK_RED: u8 = 18;
    /// Dark blue (blue coin outline).
    pub const DARK_BLUE: u8 = 19;
}

/// RGBA of each colour index.
pub const PALETTE: [[u8; 4]; 20] = [
    [246, 244, 238, 255], // background
    [28, 28, 32, 255],    // ink
    [200, 198, 190, 255], // grid
    [236, 226, 204, 255], // floor
    [150, 106, 64, 255],  // counter
    [64, 64, 70, 255],    // pot
    [236, 196, 40, 255],  // onion
    [255, 255, 255, 255], // plate
    [232, 112, 36, 255],  // soup
    [56, 168, 80, 255],   // green
    [218, 48, 48, 255],   // red
    [44, 96, 220, 255],   // blue
    [255, 236, 96, 255],  // zap
    [86, 86, 92, 255],    // wall
    [226, 224, 218, 255], // panel
    [240, 204, 32, 255],  // yellow
    [184, 60, 184, 255],  // magenta
    [150, 150, 150, 255], // muted
    [140, 24, 24, 255],   // dark red
    [20, 50, 130, 255],   // dark blue
];

/// A picture of `width × height` palette indices, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Canvas {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Palette index of each pixel, row-major.
    pub pixels: Vec<u8>,
}

/// Width of one glyph cell (5 pixels and one of spacing) at scale 1.
pub const GLYPH_ADVANCE: usize = 6;
/// Height of a glyph at scale 1.
pub const GLYPH_HEIGHT: usize = 7;

impl Canvas {
    /// A canvas filled with `fill`.
    pub fn new(width: usize, height: usize, fill: u8) -> Self {
        Canvas { width, height, pixels: vec![fill; width * height] }
    }

    /// The colour index at `(x, y)`.
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.pixels[y * self.width + x]
    }

    fn put(&mut self, x: i64, y: i64, c: u8) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            self.pixels[y as usize * self.width + x as usize] = c;
        }
    }

    /// Fill the rectangle at `(x, y)` of size `w × h` (clipped to the canvas).
    pub fn rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: u8) {
        for yy in y.max(0)..(y + h).min(self.height as i64) {
            for xx in x.max(0)..(x + w).min(self.width as i64) {
                self.pixels[yy as usize * self.width + xx as usize] = c;
            }
        }
    }

    /// The outline of a rectangle, `t` pixels thick, inside its bounds.
    pub fn outline(&mut self, x: i64, y: i64, w: i64, h: i64, t: i64, c: u8) {
        self.rect(x, y, w, t, c);
        self.rect(x, y + h - t, w, t, c);
        self.rect(x, y, t, h, c);
        self.rect(x + w - t, y, t, h, c);
    }

    /// A filled disc of radius `r` around `(cx, cy)`.
    pub fn disc(&mut self, cx: i64, cy: i64, r: i64, c: u8) {
        for dy in -r..=r {
            for dx in -r..=r {
                if dx * dx + dy * dy <= r * r {
                    self.put(cx + dx, cy + dy, c);
                }
            }
        }
    }

    /// A filled triangle (pixel centres inside or on an edge).
    pub fn triangle(&mut self, p: [(i64, i64); 3], c: u8) {
        let edge = |a: (i64, i64), b: (i64, i64), x: i64, y: i64| {
            (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0)
        };
        let (x0, x1) = (p.iter().map(|q| q.0).min(), p.iter().map(|q| q.0).max());
        let (y0, y1) = (p.iter().map(|q| q.1).min(), p.iter().map(|q| q.1).max());
        let (Some(x0), Some(x1), Some(y0), Some(y1)) = (x0, x1, y0, y1) else { return };
        for y in y0..=y1 {
            for x in x0..=x1 {
                let w = [edge(p[0], p[1], x, y), edge(p[1], p[2], x, y), edge(p[2], p[0], x, y)];
                if w.iter().all(|&v| v >= 0) || w.iter().all(|&v| v <= 0) {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// Write `text` with its top-left corner at `(x, y)`, each font pixel `scale × scale`.
    /// Lower case is drawn as upper case; characters without a glyph as `?`.
    pub fn text(&mut self, x: i64, y: i64, scale: i64, text: &str, c: u8) {
        for (i, ch) in text.chars().enumerate() {
            let rows = glyph(ch);
            let left = x + i as i64 * GLYPH_ADVANCE as i64 * scale;
            for (row, bits) in rows.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        self.rect(left + col * scale, y + row as i64 * scale, scale, scale, c);
                    }
                }
            }
        }
    }

    /// Width in pixels of `text` at `scale`.
    pub fn text_width(text: &str, scale: i64) -> i64 {
        let n = text.chars().count() as i64;
        (n * GLYPH_ADVANCE as i64 - 1).max(0) * scale
    }

    /// Write `text` centred on `(cx, cy)`.
    pub fn text_centred(&mut self, cx: i64, cy: i64, scale: i64, text: &str, c: u8) {
        let w = Self::text_width(text, scale);
        self.text(cx - w / 2, cy - GLYPH_HEIGHT as i64 * scale / 2, scale, text, c);
    }

    /// The pixels as RGBA bytes.
    pub fn rgba(&self) -> Vec<u8> {
        self.pixels.iter().flat_map(|&p| PALETTE[p as usize]).collect()
    }
}

/// The 5×7 rows of `ch` (bit 4 is the left column).
fn glyph(ch: char) -> [u8; 7] {
    match ch.to_ascii_uppercase() {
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
        'A' => [0x0E, 0x11, 0x11, 0x11, 0x1F, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        ':' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00],
        '/' => [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '*' => [0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00],
        _ => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_cover_the_pixels_they_should() {
        let mut c = Canvas::new(20, 20, colour::BACKGROUND);
        c.disc(10, 10, 3, colour::RED);
        assert_eq!(c.get(10, 7), colour::RED);
        assert_eq!(c.get(13, 10), colour::RED);
        assert_eq!(c.get(13, 13), colour::BACKGROUND, "the corner of the box is outside");
        c.triangle([(0, 0), (8, 0), (0, 8)], colour::BLUE);
        assert_eq!((c.get(1, 1), c.get(7, 7)), (colour::BLUE, colour::BACKGROUND));
        c.outline(0, 12, 8, 8, 1, colour::INK);
        assert_eq!((c.get(0, 12), c.get(7, 19), c.get(3, 15)), (1, 1, 0));
        c.rect(-5, -5, 100, 1, colour::ZAP); // clipped, no panic
    }

    #[test]
    fn text_draws_the_glyph_bits() {
        let mut c = Canvas::new(12, 7, colour::BACKGROUND);
        c.text(0, 0, 1, "1L", colour::INK);
        // '1': column 2 of every row but the last; 'L' starts at x = 6 with its left column.
        assert!((0..6).all(|y| c.get(2, y) == colour::INK));
        assert!((0..7).all(|y| c.get(6, y) == colour::INK));
        assert_eq!(c.get(0, 3), colour::BACKGROUND);
        assert_eq!(Canvas::text_width("1L", 2), 22);
        assert_eq!(c.rgba().len(), 12 * 7 * 4);
    }
}

//! A chart as a list of marks (bars, lines, points, labels) that renders two ways: SVG,
//! crisp at any size (`eval plot`'s `.svg` files, the report's inline charts), and the
//! raster [`Canvas`] (`eval plot`'s `.png` files). One drawing, two outputs, so the two
//! never disagree.
//!
//! The promise a chart keeps is checked on the marks, not on pixels: no label runs off
//! the chart ([`Chart::clipped_labels`]) and no label overlaps a bar, a point, an error
//! bar or another label ([`Chart::overlapping_labels`]). A label's box is its bitmap
//! size (8 px a character, 10 px high), which also holds the SVG's 11 px monospace text
//! (about 6.6 px a character).

use crate::viz::escape;
use crate::viz::Canvas;

/// Pixel box, inclusive: (x0, y0, x1, y1).
type Box2 = (i64, i64, i64, i64);

#[derive(Clone, Debug)]
enum Mark {
    /// A filled rectangle that labels must keep clear of (a bar, a legend swatch).
    Rect {
        b: Box2,
        color: [u8; 3],
    },
    /// A line; `solid` ones (error bars, data lines) are kept clear of labels, thin grid
    /// and axis lines are not.
    Line {
        from: (i64, i64),
        to: (i64, i64),
        color: [u8; 3],
        width: i64,
        solid: bool,
    },
    Disc {
        c: (i64, i64),
        r: i64,
        color: [u8; 3],
    },
    Text {
        at: (i64, i64),
        s: String,
        color: [u8; 3],
    },
}

/// A chart `w` × `h` pixels on white.
#[derive(Clone, Debug)]
pub struct Chart {
    pub w: i64,
    pub h: i64,
    marks: Vec<Mark>,
}

fn boxes_meet(a: Box2, b: Box2) -> bool {
    a.0 <= b.2 && b.0 <= a.2 && a.1 <= b.3 && b.1 <= a.3
}

impl Chart {
    pub fn new(w: i64, h: i64) -> Self {
        Chart { w, h, marks: Vec::new() }
    }
    /// The width of a label of `s`.
    pub fn text_width(s: &str) -> i64 {
        Canvas::text_width(s, 1)
    }
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, color: [u8; 3]) {
        self.marks.push(Mark::Rect { b: (x0.min(x1), y0.min(y1), x0.max(x1), y0.max(y1)), color });
    }
    /// A grid or axis line: labels may cross it.
    pub fn rule(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, color: [u8; 3]) {
        self.marks.push(Mark::Line { from: (x0, y0), to: (x1, y1), color, width: 1, solid: false });
    }
    /// A line that carries data (an error bar, a curve): labels keep clear of it.
    pub fn line(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, color: [u8; 3], width: i64) {
        self.marks.push(Mark::Line { from: (x0, y0), to: (x1, y1), color, width, solid: true });
    }
    pub fn disc(&mut self, cx: i64, cy: i64, r: i64, color: [u8; 3]) {
        self.marks.push(Mark::Disc { c: (cx, cy), r, color });
    }
    /// A label with its top-left corner at (x, y).
    pub fn text(&mut self, x: i64, y: i64, s: &str, color: [u8; 3]) {
        self.marks.push(Mark::Text { at: (x, y), s: s.to_string(), color });
    }

    fn text_box(at: (i64, i64), s: &str) -> Box2 {
        (at.0, at.1 - 1, at.0 + Self::text_width(s) - 1, at.1 + 9)
    }
    fn obstacle_box(m: &Mark) -> Option<Box2> {
        match *m {
            Mark::Rect { b, .. } => Some(b),
            Mark::Line { from, to, width, solid: true, .. } => {
                let h = (width / 2).max(0);
                Some((from.0.min(to.0) - h, from.1.min(to.1) - h, from.0.max(to.0) + h, from.1.max(to.1) + h))
            }
            Mark::Disc { c, r, .. } => Some((c.0 - r, c.1 - r, c.0 + r, c.1 + r)),
            _ => None,
        }
    }

    /// The labels that reach outside the chart.
    pub fn clipped_labels(&self) -> Vec<String> {
        self.marks
            .iter()
            .filter_map(|m| match m {
                Mark::Text { at, s, .. } => {
                    let b = Self::text_box(*at, s);
                    (b.0 < 0 || b.1 < 0 || b.2 >= self.w || b.3 >= self.h).then(|| s.clone())
                }
                _ => None,
            })
            .collect()
    }

    /// Each label that overlaps a bar, a point, a data line or another label, with what it
    /// overlaps (empty: every label stands clear). A diagonal data line is judged by its
    /// bounding box, which errs on the side of calling an overlap.
    pub fn overlapping_labels(&self) -> Vec<String> {
        let texts: Vec<(Box2, &str)> = self
            .marks
            .iter()
            .filter_map(|m| match m {
                Mark::Text { at, s, .. } => Some((Self::text_box(*at, s), s.as_str())),
                _ => None,
            })
            .collect();
        let mut out = Vec::new();
        for (i, (b, s)) in texts.iter().enumerate() {
            for (o, t) in &texts[i + 1..] {
                if boxes_meet(*b, *o) {
                    out.push(format!("label {s:?} overlaps label {t:?}"));
                }
            }
            for m in &self.marks {
                if let Some(o) = Self::obstacle_box(m) {
                    if boxes_meet(*b, o) {
                        out.push(format!("label {s:?} overlaps a mark at {o:?}"));
                    }
                }
            }
        }
        out
    }

    /// The chart drawn on a raster canvas.
    pub fn to_canvas(&self) -> Canvas {
        let mut c = Canvas::new(self.w.max(1) as usize, self.h.max(1) as usize, [255, 255, 255]);
        for m in &self.marks {
            match m {
                Mark::Rect { b, color } => c.rect(b.0, b.1, b.2, b.3, *color),
                Mark::Line { from, to, color, width, .. } => c.line(from.0, from.1, to.0, to.1, *color, *width),
                Mark::Disc { c: p, r, color } => c.disc(p.0, p.1, *r, *color),
                Mark::Text { at, s, color } => c.text(at.0, at.1, s, *color, 1),
            }
        }
        c
    }

    /// The chart as a standalone SVG document (no external references).
    pub fn to_svg(&self) -> String {
        self.svg(" xmlns=\"http://www.w3.org/2000/svg\"")
    }

    /// The chart as an `<svg>` element inside an HTML page (which needs no namespace).
    /// `role="img"` and the title make it read as a picture with a caption.
    pub fn html_element(&self, title: &str) -> String {
        self.svg(&format!(" role=\"img\" aria-label=\"{}\" class=\"chart\"", escape(title)))
    }

    fn svg(&self, attrs: &str) -> String {
        let rgb = |c: &[u8; 3]| format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2]);
        let mut s = format!(
            "<svg{attrs} width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
             font-family=\"DejaVu Sans Mono, Menlo, Consolas, monospace\" font-size=\"11\">\n\
             <rect width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n",
            w = self.w,
            h = self.h
        );
        for m in &self.marks {
            s.push_str(&match m {
                Mark::Rect { b, color } => format!(
                    "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"{}\"/>\n",
                    b.0,
                    b.1,
                    b.2 - b.0 + 1,
                    b.3 - b.1 + 1,
                    rgb(color)
                ),
                Mark::Line { from, to, color, width, .. } => format!(
                    "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{}\" stroke-width=\"{}\" stroke-linecap=\"square\"/>\n",
                    from.0 as f64 + 0.5,
                    from.1 as f64 + 0.5,
                    to.0 as f64 + 0.5,
                    to.1 as f64 + 0.5,
                    rgb(color),
                    width
                ),
                Mark::Disc { c, r, color } => {
                    format!("<circle cx=\"{}\" cy=\"{}\" r=\"{}\" fill=\"{}\"/>\n", c.0 as f64 + 0.5, c.1 as f64 + 0.5, r, rgb(color))
                }
                // The bitmap's 8-px glyphs sit on row 7; 11 px text's baseline there too.
                Mark::Text { at, s, color } => {
                    format!("<text x=\"{}\" y=\"{}\" fill=\"{}\">{}</text>\n", at.0, at.1 + 8, rgb(color), escape(s))
                }
            });
        }
        s.push_str("</svg>\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_label_on_a_bar_or_on_another_label_is_called_an_overlap_and_one_beside_it_is_not() {
        let mut c = Chart::new(200, 100);
        c.rect(10, 40, 50, 99, [0, 0, 255]);
        c.text(12, 26, "0.84", [0, 0, 0]);
        c.rule(0, 35, 200, 35, [200, 200, 200]);
        assert!(c.overlapping_labels().is_empty(), "{:?}", c.overlapping_labels());
        c.text(12, 36, "0.99", [0, 0, 0]);
        assert_eq!(c.overlapping_labels().len(), 2, "{:?}", c.overlapping_labels()); // the bar and "0.84"
        assert!(c.clipped_labels().is_empty());
        c.text(190, 5, "off", [0, 0, 0]);
        assert_eq!(c.clipped_labels(), ["off"]);
    }

    #[test]
    fn the_svg_is_one_document_with_every_mark_and_its_text_escaped() {
        let mut c = Chart::new(120, 40);
        c.rect(0, 0, 9, 9, [31, 119, 180]);
        c.line(0, 20, 100, 20, [0, 0, 0], 2);
        c.disc(50, 30, 4, [0, 0, 0]);
        c.text(20, 0, "a<b & c", [0, 0, 0]);
        let svg = c.to_svg();
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\"") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("fill=\"#1f77b4\"") && svg.contains("<line") && svg.contains("<circle") && svg.contains("a&lt;b &amp; c"));
        assert_eq!(c.to_canvas().w, 120);
        let inline = c.html_element("a \"chart\"");
        assert!(inline.starts_with("<svg role=\"img\" aria-label=\"a &quot;chart&quot;\"") && !inline.contains("http"));
    }
}

//! PNG line charts for `supervisor profile` (and the report): panels stacked vertically, each
//! with its series and a legend. Text is drawn with a TTF font of the system (plotters'
//! `ab_glyph`, no C libraries): `$SUPERVISOR_FONT`, else DejaVu Sans or Liberation Sans.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;

/// Where the plots' font is looked for, in order (after `$SUPERVISOR_FONT`).
const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];
const FONT: &str = "sans-serif";
const PANEL_HEIGHT_PX: u32 = 300;
const WIDTH_PX: u32 = 1100;
const MARGIN_PX: u32 = 8;
const X_LABEL_AREA_PX: u32 = 36;
const Y_LABEL_AREA_PX: u32 = 64;
const CAPTION_PX: u32 = 18;

/// The plotting area of a panel, px (about: plotters lays the caption out itself).
fn plot_area_px() -> (f64, f64) {
    let w = WIDTH_PX - Y_LABEL_AREA_PX - 2 * MARGIN_PX;
    let h = PANEL_HEIGHT_PX - X_LABEL_AREA_PX - CAPTION_PX - 4 * MARGIN_PX;
    (f64::from(w), f64::from(h))
}

/// The ranges widened about their centres so that a unit spans as many pixels on both axes.
fn equal_scale(x: (f64, f64), y: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let (w, h) = plot_area_px();
    let per_px = ((x.1 - x.0) / w).max((y.1 - y.0) / h);
    let widen = |r: (f64, f64), px: f64| {
        let (mid, half) = ((r.0 + r.1) / 2.0, per_px * px / 2.0);
        (mid - half, mid + half)
    };
    (widen(x, w), widen(y, h))
}

/// The series' colours, in order.
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];
/// Limits (budgets, periods) are drawn in red.
const LIMIT: RGBColor = RGBColor(214, 39, 40);

/// One line of a panel.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// A limit (budget) rather than data: drawn in red.
    pub limit: bool,
}

/// How an axis is drawn: the values given are log10 of the quantity when `log10`.
#[derive(Clone, Copy, Default)]
pub struct Axis<'a> {
    pub label: &'a str,
    pub log10: bool,
}

pub struct Panel<'a> {
    pub title: String,
    pub x: Axis<'a>,
    pub y: Axis<'a>,
    pub series: Vec<Series>,
    /// What happened when (pushes, faults, mode changes): a vertical line at each x, labelled.
    pub marks: Vec<Mark>,
    /// A metre is as long on both axes (a path): the shorter range is widened.
    pub equal_axes: bool,
}

/// An event on a time axis.
#[derive(Clone, Debug)]
pub struct Mark {
    pub x: f64,
    pub label: String,
}

/// Marks are grey, behind the data.
const MARK: RGBColor = RGBColor(150, 150, 150);

fn font() -> Result<()> {
    static FONT_LOADED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT_LOADED
        .get_or_init(|| {
            let candidates: Vec<PathBuf> = std::env::var_os("SUPERVISOR_FONT")
                .map(PathBuf::from)
                .into_iter()
                .chain(FONT_PATHS.iter().map(PathBuf::from))
                .collect();
            let Some(path) = candidates.iter().find(|p| p.is_file()) else {
                return Err(format!(
                    "no TTF font for the plots' text (looked for {}); install fonts-dejavu-core \
                     or set SUPERVISOR_FONT to a .ttf file",
                    FONT_PATHS.join(", ")
                ));
            };
            let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
            plotters::style::register_font(
                FONT,
                FontStyle::Normal,
                Box::leak(bytes.into_boxed_slice()),
            )
            .map_err(|_| format!("{}: not a font plotters can read", path.display()))
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

fn bounds(points: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = points
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = if hi > lo { 0.04 * (hi - lo) } else { 0.5 };
    Some((lo - pad, hi + pad))
}

fn tick_label(v: f64, log10: bool) -> String {
    if log10 {
        let v = 10f64.powf(v);
        return if v >= 10.0 {
            format!("{v:.0}")
        } else if v >= 0.1 {
            format!("{v:.1}")
        } else {
            format!("{v:.0e}")
        };
    }
    let a = v.abs();
    if a < 1e-9 {
        "0".to_owned()
    } else if a >= 1e5 {
        format!("{v:.0e}")
    } else if a >= 100.0 || v.fract().abs() < 1e-9 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// Draws `panels` one above the other into `path` (PNG).
pub fn panels_png(path: &Path, panels: &[Panel]) -> Result<()> {
    font()?;
    if panels.is_empty() {
        bail!("{}: nothing to plot", path.display());
    }
    let height = PANEL_HEIGHT_PX * panels.len() as u32;
    let mut rgb = vec![0u8; WIDTH_PX as usize * height as usize * 3];
    let draw = |rgb: &mut [u8]| -> std::result::Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::with_buffer(rgb, (WIDTH_PX, height)).into_drawing_area();
        root.fill(&WHITE)?;
        for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
            let all = || panel.series.iter().flat_map(|s| s.points.iter());
            let (Some(xr), Some(yr)) = (bounds(all().map(|p| p.0)), bounds(all().map(|p| p.1)))
            else {
                continue;
            };
            let (xr, yr) = if panel.equal_axes {
                equal_scale(xr, yr)
            } else {
                (xr, yr)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, (FONT, CAPTION_PX))
                .margin(MARGIN_PX)
                .x_label_area_size(X_LABEL_AREA_PX)
                .y_label_area_size(Y_LABEL_AREA_PX)
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
            let (xl, yl) = (panel.x.log10, panel.y.log10);
            chart
                .configure_mesh()
                .x_desc(panel.x.label)
                .y_desc(panel.y.label)
                .x_label_formatter(&|v| tick_label(*v, xl))
                .y_label_formatter(&|v| tick_label(*v, yl))
                .label_style((FONT, 13))
                .draw()?;
            for m in panel.marks.iter().filter(|m| m.x >= xr.0 && m.x <= xr.1) {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(m.x, yr.0), (m.x, yr.1)],
                    MARK.stroke_width(1),
                )))?;
                chart.draw_series(std::iter::once(Text::new(
                    m.label.clone(),
                    (m.x, yr.1),
                    (FONT, 11).into_font().color(&MARK.mix(1.0)),
                )))?;
            }
            let mut colours = PALETTE.iter().cycle();
            for s in &panel.series {
                let colour = if s.limit {
                    LIMIT
                } else {
                    colours.next().copied().unwrap_or(BLACK)
                };
                let style = colour.stroke_width(if s.limit { 2 } else { 1 });
                chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), style))?
                    .label(s.label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 13))
                .draw()?;
        }
        root.present()?;
        Ok(())
    };
    draw(&mut rgb)
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("drawing {}", path.display()))?;
    write_png(path, WIDTH_PX, height, &rgb)
}

/// Writes an RGB image as a PNG: indexed when it has at most 256 colours (a chart's flat
/// colours and the font's grey edges mostly are), else RGB; best deflate either way. The
/// charts were 660–860 KB as plotters' default RGB encoding wrote them.
fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Best);
    let indexed = palette_of(rgb);
    let data = match &indexed {
        Some((palette, indices)) => {
            encoder.set_color(png::ColorType::Indexed);
            encoder.set_palette(palette.as_slice());
            encoder.set_filter(png::FilterType::NoFilter);
            indices.as_slice()
        }
        None => {
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
            rgb
        }
    };
    let write = || -> std::result::Result<(), png::EncodingError> {
        let mut writer = encoder.write_header()?;
        writer.write_image_data(data)?;
        writer.finish()
    };
    write().with_context(|| format!("writing {}", path.display()))
}

/// The palette (RGB triples) and each pixel's index, if the image has at most 256 colours.
fn palette_of(rgb: &[u8]) -> Option<(Vec<u8>, Vec<u8>)> {
    let mut index_of = std::collections::HashMap::<[u8; 3], u8>::new();
    let mut palette = Vec::new();
    let mut indices = Vec::with_capacity(rgb.len() / 3);
    for px in rgb.chunks_exact(3) {
        let colour = [px[0], px[1], px[2]];
        let index = match index_of.get(&colour) {
            Some(&i) => i,
            None => {
                let i = u8::try_from(index_of.len()).ok()?;
                index_of.insert(colour, i);
                palette.extend_from_slice(&colour);
                i
            }
        };
        indices.push(index);
    }
    Some((palette, indices))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_axes_give_a_metre_the_same_pixels_both_ways() {
        let ((x0, x1), (y0, y1)) = equal_scale((0.0, 2.0), (-0.1, 0.1));
        let (w, h) = plot_area_px();
        assert!(((x1 - x0) / w - (y1 - y0) / h).abs() < 1e-12);
        // The longer range is kept, the shorter one widened about its centre.
        assert_eq!((x0, x1), (0.0, 2.0));
        assert!((y0 + y1).abs() < 1e-12 && y1 > 0.1);
    }
}

//! PNG figures from plain data: learning curves, lineworld policies (the paper's Fig. 12) and
//! gridworld visitation and Q-value arrows (Fig. 1).
//!
//! Every function takes numbers, not algorithms or datasets, so the figures can be drawn from
//! logged metrics as well as from a live run. Text is rendered with the system's sans-serif font,
//! found through fontconfig; when none is found the functions return [`PlotError::Font`] before
//! drawing anything. Bad input (mismatched lengths, NaN, cells outside the grid) is rejected
//! with an error naming the offending value, never drawn silently.
//!
//! It calls nothing else of the crate; the analyses and the experiments draw with it.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Errors from drawing a figure.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// No font could be loaded for the figure's text.
    #[error(
        "no usable sans-serif font for plot text (fonts are found through fontconfig): {message}"
    )]
    Font {
        /// The font library's message.
        message: String,
    },
    /// Drawing or writing the PNG failed.
    #[error("cannot draw plot {path}: {message}")]
    Draw {
        /// The PNG being written.
        path: PathBuf,
        /// The drawing library's message.
        message: String,
    },
    /// There is nothing to draw.
    #[error("nothing to plot: {what}")]
    NoData {
        /// What was empty.
        what: String,
    },
    /// An input has the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    LengthMismatch {
        /// The input.
        what: String,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// An input value is NaN, infinite or out of its domain.
    #[error("{what} is {value}, which cannot be plotted")]
    BadValue {
        /// The value's place in the input.
        what: String,
        /// The value.
        value: f64,
    },
    /// A cell lies outside the grid.
    #[error("{what} (x, y) = ({x}, {y}) lies outside the {width} x {height} grid")]
    OutsideGrid {
        /// The cell's role.
        what: String,
        /// Its x.
        x: usize,
        /// Its y.
        y: usize,
        /// The grid width.
        width: usize,
        /// The grid height.
        height: usize,
    },
}

/// One line of a curve plot, with an optional shaded band (for example mean ± std over seeds).
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// The line's (x, y) points, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// The band as (x, lower, upper) points, in x order.
    pub band: Option<Vec<(f64, f64, f64)>>,
}

/// Everything [`plot_gridworld`] shows about one gridworld policy. Per-cell arrays are
/// row-major by y then x (index `y * width + x`), the order of the gridworld layout's cells.
#[derive(Debug, Clone, Copy)]
pub struct GridworldPlot<'a> {
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// The wall cells (x, y).
    pub walls: &'a [(usize, usize)],
    /// The start cell.
    pub start: (usize, usize),
    /// The goal cell.
    pub goal: (usize, usize),
    /// The doorway, drawn as a green triangle, if any.
    pub doorway: Option<(usize, usize)>,
    /// State-visitation probability per cell (`width * height` values, each ≥ 0).
    pub visitation: &'a [f64],
    /// Q-values per cell in the order Up, Down, Left, Right (`width * height` entries; those of
    /// walls and the goal are not drawn).
    pub q_values: &'a [[f32; 4]],
}

const FONT: &str = "sans-serif";
const TITLE_SIZE: u32 = 22;
const LABEL_SIZE: u32 = 15;
const WALL: RGBColor = RGBColor(128, 128, 128);
const DOORWAY: RGBColor = RGBColor(0, 170, 60);
/// Diverging colours for lineworld actions: −1, 0, +1.
const ACTION_LEFT: RGBColor = RGBColor(178, 24, 43);
const ACTION_ZERO: RGBColor = RGBColor(247, 247, 247);
const ACTION_RIGHT: RGBColor = RGBColor(33, 102, 172);
/// The most-visited colour of the visitation heatmap (zero visits is white).
const VISITED: RGBColor = RGBColor(8, 48, 107);

/// Draw learning curves into the PNG at `path`, one coloured line (and band) per curve, with a
/// legend.
pub fn plot_curves(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Curve],
) -> Result<(), PlotError> {
    let (x_range, y_range) = curve_ranges(series)?;
    check_font()?;
    let draw = drawing_error(path);
    let root = BitMapBackend::new(path, (1000, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(&draw)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, TITLE_SIZE))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range, y_range)
        .map_err(&draw)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&|v| tick_label(*v))
        .y_label_formatter(&|v| tick_label(*v))
        .label_style((FONT, LABEL_SIZE))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(&draw)?;
    for (i, curve) in series.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        if let Some(band) = &curve.band {
            let outline: Vec<(f64, f64)> = band
                .iter()
                .map(|&(x, _, hi)| (x, hi))
                .chain(band.iter().rev().map(|&(x, lo, _)| (x, lo)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.2).filled(),
                )))
                .map_err(&draw)?;
        }
        chart
            .draw_series(LineSeries::new(
                curve.points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(&draw)?
            .label(curve.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .label_font((FONT, LABEL_SIZE))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(&draw)?;
    root.present().map_err(&draw)
}

/// Draw lineworld policies in the style of the paper's Fig. 12 into the PNG at `path`: one row
/// per `(method, actions)` entry, one cell per lineworld state (S first, G last), coloured by
/// the learned action from −1 (red, left) through 0 (white) to +1 (blue, right), with a colour
/// bar. Actions outside [-1, 1] are shown at the nearer end of the scale.
pub fn plot_lineworld_policies(path: &Path, rows: &[(String, Vec<f32>)]) -> Result<(), PlotError> {
    let cells = check_policy_rows(rows)?;
    check_font()?;
    let label_width = rows
        .iter()
        .map(|(name, _)| text_width(name))
        .try_fold(0, |widest, width| width.map(|w| widest.max(w)))?;
    let draw = drawing_error(path);
    let height = 150 + 40 * rows.len() as u32;
    let root = BitMapBackend::new(path, (1300, height)).into_drawing_area();
    root.fill(&WHITE).map_err(&draw)?;
    let titled = root
        .titled("Learned action per lineworld state", (FONT, TITLE_SIZE))
        .map_err(&draw)?;
    let (policy_area, bar_area) = titled.split_horizontally(1140);

    // Rows are drawn top-down in input order; the strip above them holds the S and G marks.
    let n_rows = rows.len() as f64;
    let marker_strip = 0.8;
    let mut chart = ChartBuilder::on(&policy_area)
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(label_width + 15)
        .build_cartesian_2d(-0.5..cells as f64 - 0.5, 0.0..n_rows + marker_strip)
        .map_err(&draw)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_y_axis()
        .x_desc("state")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style((FONT, LABEL_SIZE))
        .draw()
        .map_err(&draw)?;
    for (r, (_, actions)) in rows.iter().enumerate() {
        let bottom = n_rows - 1.0 - r as f64;
        chart
            .draw_series(actions.iter().enumerate().map(|(cell, &a)| {
                let left = cell as f64 - 0.5;
                Rectangle::new(
                    [(left, bottom), (left + 1.0, bottom + 1.0)],
                    action_colour(a).filled(),
                )
            }))
            .map_err(&draw)?;
        let (label_x, label_y) = chart.backend_coord(&(-0.5, bottom + 0.5));
        root.draw(&Text::new(
            rows[r].0.as_str(),
            (label_x - 8, label_y),
            text_style(LABEL_SIZE, HPos::Right),
        ))
        .map_err(&draw)?;
    }
    let marker_y = n_rows + marker_strip / 2.0;
    let markers = [("S", 0.0), ("G", cells as f64 - 1.0)];
    chart
        .draw_series(markers.iter().map(|&(mark, x)| {
            Text::new(
                mark,
                (x, marker_y),
                text_style(LABEL_SIZE + 3, HPos::Center),
            )
        }))
        .map_err(&draw)?;
    draw_action_colour_bar(&bar_area, path)?;
    root.present().map_err(&draw)
}

/// Draw a gridworld policy in the style of the paper's Fig. 1 into the PNG at `path`.
///
/// Left: the state-visitation heatmap, white for unvisited and darker for more visited (scaled
/// to the most-visited cell). Right: four arrows per free cell, one per action, whose length and
/// darkness grow with its Q-value, min-max normalised over all free non-goal cells so that the
/// value landscape is comparable across cells; the greedy action's arrow is drawn thicker.
/// Walls are grey, S and G are lettered and the doorway is a green triangle in both panels.
pub fn plot_gridworld(path: &Path, title: &str, grid: &GridworldPlot) -> Result<(), PlotError> {
    check_gridworld(grid)?;
    check_font()?;
    let draw = drawing_error(path);
    let root = BitMapBackend::new(path, (1300, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(&draw)?;
    let titled = root.titled(title, (FONT, TITLE_SIZE)).map_err(&draw)?;
    let (visitation_area, q_area) = titled.split_horizontally(650);
    draw_visitation_panel(&visitation_area, grid, path)?;
    draw_q_panel(&q_area, grid, path)?;
    root.present().map_err(&draw)
}

/// A labelled grid of numbers: `values[row * columns.len() + column]`, `None` for an empty
/// cell. Drawn by [`plot_heatmap`].
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap<'a> {
    /// The label of each row, top row first.
    pub rows: &'a [String],
    /// The label of each column, left first.
    pub columns: &'a [String],
    /// What the rows are.
    pub row_title: &'a str,
    /// What the columns are.
    pub column_title: &'a str,
    /// The cells, row-major.
    pub values: &'a [Option<f64>],
}

/// Draws a heatmap (white at the smallest value, dark blue at the largest) with each cell's
/// value written in it, into the PNG at `path` (the paper's Fig. 3 c–d and Fig. 7).
pub fn plot_heatmap<'a>(path: &Path, title: &str, map: &Heatmap<'a>) -> Result<(), PlotError> {
    let (rows, columns) = (map.rows.len(), map.columns.len());
    if rows == 0 || columns == 0 {
        return Err(PlotError::NoData {
            what: "a heatmap without rows or columns".to_string(),
        });
    }
    if map.values.len() != rows * columns {
        return Err(PlotError::LengthMismatch {
            what: "the heatmap's values".to_string(),
            expected: rows * columns,
            got: map.values.len(),
        });
    }
    let present: Vec<f64> = map.values.iter().flatten().copied().collect();
    for &v in &present {
        check_finite(|| "a heatmap value".to_string(), v)?;
    }
    let low = present.iter().copied().fold(f64::INFINITY, f64::min);
    let high = present.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    check_font()?;
    let draw = drawing_error(path);
    let root = BitMapBackend::new(path, (200 + 110 * columns as u32, 160 + 70 * rows as u32))
        .into_drawing_area();
    root.fill(&WHITE).map_err(&draw)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, LABEL_SIZE + 3))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(-0.5..columns as f64 - 0.5, -0.5..rows as f64 - 0.5)
        .map_err(&draw)?;
    let label = |labels: &'a [String]| {
        move |v: &f64| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        }
    };
    let row_label = |v: &f64| label(map.rows)(&(rows as f64 - 1.0 - v));
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(columns)
        .y_labels(rows)
        .x_label_formatter(&label(map.columns))
        .y_label_formatter(&row_label)
        .x_desc(map.column_title)
        .y_desc(map.row_title)
        .label_style((FONT, LABEL_SIZE))
        .draw()
        .map_err(&draw)?;
    for r in 0..rows {
        for c in 0..columns {
            let y = (rows - 1 - r) as f64;
            let corners = [(c as f64 - 0.5, y - 0.5), (c as f64 + 0.5, y + 0.5)];
            let (fill, text) = match map.values[r * columns + c] {
                Some(v) => {
                    let level = if high > low {
                        (v - low) / (high - low)
                    } else {
                        0.5
                    };
                    (blend(WHITE, VISITED, level), tick_label(v))
                }
                None => (RGBColor(235, 235, 235), "—".to_string()),
            };
            let ink = if luminance(fill) < 0.5 { WHITE } else { BLACK };
            chart
                .draw_series([Rectangle::new(corners, fill.filled())])
                .map_err(&draw)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    text,
                    (c as f64, y),
                    text_style(LABEL_SIZE, HPos::Center).color(&ink),
                )))
                .map_err(&draw)?;
        }
    }
    root.present().map_err(&draw)
}

type GridChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart whose unit cells are centred on integer (x, y), with walls, S, G and the doorway.
fn grid_chart<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    caption: &str,
    grid: &GridworldPlot,
    cell_fill: impl Fn(usize, usize) -> RGBColor,
    path: &Path,
) -> Result<GridChart<'a, 'b>, PlotError> {
    let draw = drawing_error(path);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, LABEL_SIZE + 3))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(35)
        .build_cartesian_2d(
            -0.5..grid.width as f64 - 0.5,
            -0.5..grid.height as f64 - 0.5,
        )
        .map_err(&draw)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(grid.width)
        .y_labels(grid.height)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style((FONT, LABEL_SIZE))
        .draw()
        .map_err(&draw)?;
    let cells = (0..grid.height).flat_map(|y| (0..grid.width).map(move |x| (x, y)));
    chart
        .draw_series(cells.clone().map(|(x, y)| {
            let colour = if grid.walls.contains(&(x, y)) {
                WALL
            } else {
                cell_fill(x, y)
            };
            Rectangle::new(cell_corners(x, y), colour.filled())
        }))
        .map_err(&draw)?;
    chart
        .draw_series(
            cells.map(|(x, y)| Rectangle::new(cell_corners(x, y), RGBColor(200, 200, 200))),
        )
        .map_err(&draw)?;
    for (mark, (x, y)) in [("S", grid.start), ("G", grid.goal)] {
        let background = cell_fill(x, y);
        let ink = if luminance(background) < 0.5 {
            WHITE
        } else {
            BLACK
        };
        chart
            .draw_series(std::iter::once(Text::new(
                mark,
                (x as f64, y as f64),
                text_style(LABEL_SIZE + 5, HPos::Center).color(&ink),
            )))
            .map_err(&draw)?;
    }
    if let Some((x, y)) = grid.doorway {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                // In the cell's lower-left corner, clear of the Q-value arrows.
                (x as f64 - 0.3, y as f64 - 0.3),
                9,
                DOORWAY.filled(),
            )))
            .map_err(&draw)?;
    }
    Ok(chart)
}

fn draw_visitation_panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    grid: &GridworldPlot,
    path: &Path,
) -> Result<(), PlotError> {
    let most_visited = grid.visitation.iter().copied().fold(0.0, f64::max);
    let shade = |x: usize, y: usize| {
        let p = grid.visitation[y * grid.width + x];
        let level = if most_visited > 0.0 {
            p / most_visited
        } else {
            0.0
        };
        blend(WHITE, VISITED, level)
    };
    grid_chart(area, "state visitation", grid, shade, path).map(|_| ())
}

fn draw_q_panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    grid: &GridworldPlot,
    path: &Path,
) -> Result<(), PlotError> {
    let draw = drawing_error(path);
    let mut chart = grid_chart(area, "Q-values per action", grid, |_, _| WHITE, path)?;
    let arrow_cells: Vec<(usize, usize)> = (0..grid.height)
        .flat_map(|y| (0..grid.width).map(move |x| (x, y)))
        .filter(|cell| !grid.walls.contains(cell) && *cell != grid.goal)
        .collect();
    let q_of = |(x, y): (usize, usize)| grid.q_values[y * grid.width + x];
    let (q_min, q_max) = arrow_cells
        .iter()
        .flat_map(|&cell| q_of(cell))
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), q| {
            (lo.min(q), hi.max(q))
        });
    let normalise = |q: f32| {
        if q_max > q_min {
            f64::from((q - q_min) / (q_max - q_min))
        } else {
            1.0
        }
    };
    // Unit vectors in the order of the Q-values: Up, Down, Left, Right.
    let directions = [(0.0, 1.0), (0.0, -1.0), (-1.0, 0.0), (1.0, 0.0)];
    for cell in arrow_cells {
        let q = q_of(cell);
        let greedy = (1..4).fold(0, |best, a| if q[a] > q[best] { a } else { best });
        for (a, &direction) in directions.iter().enumerate() {
            let strength = normalise(q[a]);
            let colour = blend(RGBColor(215, 215, 215), BLACK, strength);
            let width = if a == greedy { 3 } else { 1 };
            let (shaft, head) = arrow(cell, direction, 0.12 + 0.3 * strength);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    shaft,
                    colour.stroke_width(width),
                )))
                .map_err(&draw)?;
            chart
                .draw_series(std::iter::once(Polygon::new(head, colour.filled())))
                .map_err(&draw)?;
        }
    }
    Ok(())
}

/// An arrow's shaft (two points) and head (a triangle), in chart coordinates.
type ArrowShape = (Vec<(f64, f64)>, Vec<(f64, f64)>);

/// The arrow of `length` cells from the centre of `cell` along the unit direction.
fn arrow((x, y): (usize, usize), (dx, dy): (f64, f64), length: f64) -> ArrowShape {
    let (cx, cy) = (x as f64, y as f64);
    let head = 0.09;
    let tip = (cx + dx * length, cy + dy * length);
    let base = (tip.0 - dx * head, tip.1 - dy * head);
    let (px, py) = (-dy * head * 0.6, dx * head * 0.6);
    (
        vec![(cx, cy), base],
        vec![tip, (base.0 + px, base.1 + py), (base.0 - px, base.1 - py)],
    )
}

fn cell_corners(x: usize, y: usize) -> [(f64, f64); 2] {
    let (x, y) = (x as f64, y as f64);
    [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)]
}

fn draw_action_colour_bar(
    area: &DrawingArea<BitMapBackend, Shift>,
    path: &Path,
) -> Result<(), PlotError> {
    let draw = drawing_error(path);
    let mut bar = ChartBuilder::on(area)
        .margin_top(20)
        .margin_bottom(55)
        .margin_right(60)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, -1.0..1.0)
        .map_err(&draw)?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(5)
        .y_label_formatter(&|v| format!("{v:+.1}"))
        .y_desc("action")
        .label_style((FONT, LABEL_SIZE))
        .draw()
        .map_err(&draw)?;
    let steps = 100;
    bar.draw_series((0..steps).map(|i| {
        let lo = -1.0 + 2.0 * i as f64 / steps as f64;
        let hi = lo + 2.0 / steps as f64;
        Rectangle::new(
            [(0.0, lo), (1.0, hi)],
            action_colour(((lo + hi) / 2.0) as f32).filled(),
        )
    }))
    .map_err(&draw)?;
    for (text, y) in [("right", 1.0), ("left", -1.0)] {
        let (px, py) = bar.backend_coord(&(1.0, y));
        area.draw(&Text::new(
            text,
            (
                px + 6 - area.get_base_pixel().0,
                py - area.get_base_pixel().1,
            ),
            text_style(LABEL_SIZE, HPos::Left),
        ))
        .map_err(&draw)?;
    }
    Ok(())
}

/// A short axis label: thousands as `k` and millions as `M` (gradient steps run into millions),
/// and no trailing zeros.
fn tick_label(value: f64) -> String {
    let (scaled, suffix) = match value.abs() {
        v if v >= 1e6 => (value / 1e6, "M"),
        v if v >= 1e3 => (value / 1e3, "k"),
        _ => (value, ""),
    };
    let text = format!("{scaled:.3}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    let text = if text == "-0" { "0" } else { text };
    format!("{text}{suffix}")
}

fn action_colour(action: f32) -> RGBColor {
    let a = f64::from(action.clamp(-1.0, 1.0));
    if a < 0.0 {
        blend(ACTION_ZERO, ACTION_LEFT, -a)
    } else {
        blend(ACTION_ZERO, ACTION_RIGHT, a)
    }
}

/// The colour `level` ∈ [0, 1] of the way from `from` to `to`.
fn blend(from: RGBColor, to: RGBColor, level: f64) -> RGBColor {
    let level = level.clamp(0.0, 1.0);
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * level).round() as u8;
    RGBColor(mix(from.0, to.0), mix(from.1, to.1), mix(from.2, to.2))
}

fn luminance(colour: RGBColor) -> f64 {
    (0.299 * f64::from(colour.0) + 0.587 * f64::from(colour.1) + 0.114 * f64::from(colour.2))
        / 255.0
}

fn text_style(size: u32, h_pos: HPos) -> TextStyle<'static> {
    (FONT, size)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(h_pos, VPos::Center))
}

/// Fail early, with a clear error, if the system has no font for the figure's text.
fn check_font() -> Result<(), PlotError> {
    text_width("0").map(|_| ())
}

fn text_width(text: &str) -> Result<u32, PlotError> {
    (FONT, LABEL_SIZE)
        .into_font()
        .box_size(text)
        .map(|(width, _)| width)
        .map_err(|e| PlotError::Font {
            message: e.to_string(),
        })
}

fn drawing_error<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn check_finite(what: impl FnOnce() -> String, value: f64) -> Result<(), PlotError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(PlotError::BadValue {
            what: what(),
            value,
        })
    }
}

/// The x and y ranges covering every point and band of `series`, padded so that a flat line
/// still gets a visible axis.
fn curve_ranges(
    series: &[Curve],
) -> Result<(std::ops::Range<f64>, std::ops::Range<f64>), PlotError> {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for curve in series {
        for (i, &(x, y)) in curve.points.iter().enumerate() {
            check_finite(|| format!("curve `{}` point {i} x", curve.label), x)?;
            check_finite(|| format!("curve `{}` point {i} y", curve.label), y)?;
            xs.push(x);
            ys.push(y);
        }
        for (i, &(x, lo, hi)) in curve.band.iter().flatten().enumerate() {
            check_finite(|| format!("curve `{}` band point {i} x", curve.label), x)?;
            check_finite(
                || format!("curve `{}` band point {i} lower", curve.label),
                lo,
            )?;
            check_finite(
                || format!("curve `{}` band point {i} upper", curve.label),
                hi,
            )?;
            xs.push(x);
            ys.extend([lo, hi]);
        }
    }
    if xs.is_empty() {
        return Err(PlotError::NoData {
            what: format!("{} curves with no points", series.len()),
        });
    }
    Ok((padded_range(&xs, 0.0), padded_range(&ys, 0.05)))
}

fn padded_range(values: &[f64], pad_fraction: f64) -> std::ops::Range<f64> {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if hi > lo {
        let pad = (hi - lo) * pad_fraction;
        (lo - pad)..(hi + pad)
    } else {
        let pad = lo.abs().max(1.0) * 0.5;
        (lo - pad)..(hi + pad)
    }
}

/// The number of cells per row, after checking that every row has the same, finite actions.
fn check_policy_rows(rows: &[(String, Vec<f32>)]) -> Result<usize, PlotError> {
    let Some((_, first)) = rows.first() else {
        return Err(PlotError::NoData {
            what: "no lineworld policy rows".to_owned(),
        });
    };
    if first.is_empty() {
        return Err(PlotError::NoData {
            what: format!("lineworld policy `{}` has no cells", rows[0].0),
        });
    }
    for (name, actions) in rows {
        if actions.len() != first.len() {
            return Err(PlotError::LengthMismatch {
                what: format!("lineworld policy `{name}`"),
                expected: first.len(),
                got: actions.len(),
            });
        }
        for (cell, &a) in actions.iter().enumerate() {
            check_finite(
                || format!("lineworld policy `{name}` action at state {cell}"),
                f64::from(a),
            )?;
        }
    }
    Ok(first.len())
}

fn check_gridworld(grid: &GridworldPlot) -> Result<(), PlotError> {
    let cells = grid.width * grid.height;
    if cells == 0 {
        return Err(PlotError::NoData {
            what: format!("a {} x {} grid has no cells", grid.width, grid.height),
        });
    }
    let named_cells = grid
        .walls
        .iter()
        .map(|&cell| ("wall", cell))
        .chain([("start", grid.start), ("goal", grid.goal)])
        .chain(grid.doorway.map(|cell| ("doorway", cell)));
    for (what, (x, y)) in named_cells {
        if x >= grid.width || y >= grid.height {
            return Err(PlotError::OutsideGrid {
                what: what.to_owned(),
                x,
                y,
                width: grid.width,
                height: grid.height,
            });
        }
    }
    for (what, got) in [
        ("visitation", grid.visitation.len()),
        ("q_values", grid.q_values.len()),
    ] {
        if got != cells {
            return Err(PlotError::LengthMismatch {
                what: what.to_owned(),
                expected: cells,
                got,
            });
        }
    }
    for (i, &p) in grid.visitation.iter().enumerate() {
        if !(p.is_finite() && p >= 0.0) {
            return Err(PlotError::BadValue {
                what: format!("visitation of cell {i}"),
                value: p,
            });
        }
    }
    for (i, q) in grid.q_values.iter().enumerate() {
        for (a, &value) in q.iter().enumerate() {
            check_finite(
                || format!("q_values of cell {i}, action {a}"),
                f64::from(value),
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

    fn assert_is_png(path: &Path) {
        let bytes = std::fs::read(path).unwrap();
        assert!(
            bytes.starts_with(PNG_MAGIC),
            "{} is not a PNG",
            path.display()
        );
        assert!(
            bytes.len() > 10_000,
            "{} has only {} bytes",
            path.display(),
            bytes.len()
        );
    }

    /// The 9 × 9 paper layout, a policy that walks up to the doorway row and then right and up,
    /// and Q-values that grow towards the goal.
    struct PaperGrid {
        walls: Vec<(usize, usize)>,
        visitation: Vec<f64>,
        q_values: Vec<[f32; 4]>,
    }

    impl PaperGrid {
        fn plot(&self) -> GridworldPlot<'_> {
            GridworldPlot {
                width: 9,
                height: 9,
                walls: &self.walls,
                start: (0, 0),
                goal: (8, 8),
                doorway: Some((4, 4)),
                visitation: &self.visitation,
                q_values: &self.q_values,
            }
        }
    }

    fn paper_grid() -> PaperGrid {
        let walls: Vec<(usize, usize)> = (0..9).filter(|&y| y != 4).map(|y| (4, y)).collect();
        let mut visitation = vec![0.0; 81];
        let route = (0..4)
            .map(|y| (0, y))
            .chain((0..8).map(|x| (x, 4)))
            .chain((4..9).map(|y| (8, y)));
        for (x, y) in route {
            visitation[y * 9 + x] += 1.0 / 17.0;
        }
        let q_values = (0..81)
            .map(|i| {
                let (x, y) = ((i % 9) as f32, (i / 9) as f32);
                let value = 0.99f32.powf(16.0 - x - y);
                [
                    value + 0.01 * y,
                    value - 0.02,
                    value - 0.03,
                    value + 0.01 * x,
                ]
            })
            .collect();
        PaperGrid {
            walls,
            visitation,
            q_values,
        }
    }

    #[test]
    fn plot_curves_writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.png");
        let curve = |label: &str, slope: f64| Curve {
            label: label.to_owned(),
            points: (0..50)
                .map(|i| (i as f64 * 1e4, slope * (i as f64).sqrt()))
                .collect(),
            band: Some(
                (0..50)
                    .map(|i| {
                        let y = slope * (i as f64).sqrt();
                        (i as f64 * 1e4, y - 5.0, y + 5.0)
                    })
                    .collect(),
            ),
        };
        let series = [
            curve("EPIC", 14.0),
            Curve {
                band: None,
                ..curve("TD3+BC", 10.0)
            },
        ];
        plot_curves(
            &path,
            "hopper-medium",
            "gradient steps",
            "normalised score",
            &series,
        )
        .unwrap();
        assert_is_png(&path);
    }

    #[test]
    fn plot_curves_rejects_nan_and_empty_input() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.png");
        let nan = Curve {
            label: "diverged".to_owned(),
            points: vec![(0.0, 1.0), (1.0, f64::NAN)],
            band: None,
        };
        let err = plot_curves(&path, "t", "x", "y", &[nan]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "curve `diverged` point 1 y is NaN, which cannot be plotted"
        );
        let err = plot_curves(&path, "t", "x", "y", &[]).unwrap_err();
        assert!(matches!(err, PlotError::NoData { .. }), "{err}");
        assert!(!path.exists());
    }

    #[test]
    fn plot_lineworld_policies_writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lineworld.png");
        let rows = vec![
            ("EPIC".to_owned(), vec![1.0; 100]),
            (
                "TD3+BC".to_owned(),
                (0..100).map(|s| if s < 60 { -1.0 } else { 0.9 }).collect(),
            ),
            (
                "CQL".to_owned(),
                (0..100).map(|s| (s as f32 / 99.0) * 2.0 - 1.0).collect(),
            ),
        ];
        plot_lineworld_policies(&path, &rows).unwrap();
        assert_is_png(&path);
    }

    #[test]
    fn plot_lineworld_policies_rejects_ragged_rows() {
        let dir = tempfile::tempdir().unwrap();
        let rows = vec![
            ("a".to_owned(), vec![1.0; 100]),
            ("b".to_owned(), vec![1.0; 99]),
        ];
        let err = plot_lineworld_policies(&dir.path().join("x.png"), &rows).unwrap_err();
        assert_eq!(
            err.to_string(),
            "lineworld policy `b` has length 99, expected 100"
        );
    }

    #[test]
    fn plot_gridworld_writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gridworld.png");
        plot_gridworld(&path, "gridworld: EPIC", &paper_grid().plot()).unwrap();
        assert_is_png(&path);
    }

    #[test]
    fn plot_gridworld_rejects_bad_cells_and_lengths() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.png");
        let paper = paper_grid();
        let grid = GridworldPlot {
            goal: (9, 8),
            ..paper.plot()
        };
        let err = plot_gridworld(&path, "t", &grid).unwrap_err();
        assert_eq!(
            err.to_string(),
            "goal (x, y) = (9, 8) lies outside the 9 x 9 grid"
        );
        let short = GridworldPlot {
            q_values: &paper.q_values[..80],
            ..paper.plot()
        };
        let err = plot_gridworld(&path, "t", &short).unwrap_err();
        assert_eq!(err.to_string(), "q_values has length 80, expected 81");
    }

    #[test]
    fn tick_labels_are_short() {
        let labels: Vec<String> = [0.0, -0.0, 2.5, 50_000.0, 1_250_000.0, -0.125, 100.0]
            .into_iter()
            .map(tick_label)
            .collect();
        assert_eq!(labels, ["0", "0", "2.5", "50k", "1.25M", "-0.125", "100"]);
    }

    #[test]
    fn action_colours_run_red_white_blue() {
        assert_eq!(action_colour(-1.0), ACTION_LEFT);
        assert_eq!(action_colour(0.0), ACTION_ZERO);
        assert_eq!(action_colour(1.0), ACTION_RIGHT);
        assert_eq!(action_colour(3.0), ACTION_RIGHT);
    }
}

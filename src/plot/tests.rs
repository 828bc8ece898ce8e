//! Tests of the plots: files decoded back, pixels and SVG text checked.

use super::*;
use ndarray::array;
use std::fs;
use std::io::Read;

fn curves() -> Vec<Series> {
    vec![
        Series {
            name: "self-play".into(),
            points: (0..50).map(|i| (f64::from(i), (f64::from(i) / 8.0).sin())).collect(),
        },
        Series {
            name: "RPG adversary".into(),
            points: vec![(0.0, -0.5), (10.0, f64::NAN), (20.0, 0.25), (f64::INFINITY, 1.0)],
        },
    ]
}

/// The text content of every `<text>` element, trimmed.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|element| {
            let body = &element[element.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

fn agents(prefix: &str, n: usize) -> Vec<String> {
    (0..n).map(|i| format!("{prefix}{i}")).collect()
}

fn grid() -> Array2<f64> {
    array![[1.0, 0.25, -0.5], [0.126, 0.874, 0.3333], [f64::NAN, 0.0, 1.5]]
}

/// A decoded 8-bit RGB picture.
struct Picture {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Picture {
    fn pixel(&self, x: usize, y: usize) -> RGBColor {
        let at = (y * self.width + x) * 3;
        RGBColor(self.rgb[at], self.rgb[at + 1], self.rgb[at + 2])
    }

    fn distinct_colours(&self) -> usize {
        let mut colours: Vec<&[u8]> = self.rgb.chunks(3).collect();
        colours.sort_unstable();
        colours.dedup();
        colours.len()
    }
}

/// Decodes a PNG here, independently of the encoder's crate: checks the signature and
/// IHDR, inflates the IDAT chunks and undoes the per-row filters (PNG spec, section 9).
fn decode_png(bytes: &[u8]) -> Picture {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be =
        |at: usize| u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let (width, height) = (be(16) as usize, be(20) as usize);
    assert_eq!((bytes[24], bytes[25], bytes[28]), (8, 2, 0), "8-bit RGB, not interlaced");
    let mut compressed = Vec::new();
    let mut at = 8;
    while at + 8 <= bytes.len() {
        let length = be(at) as usize;
        if &bytes[at + 4..at + 8] == b"IDAT" {
            compressed.extend_from_slice(&bytes[at + 8..at + 8 + length]);
        }
        at += 12 + length;
    }
    let mut raw = Vec::new();
    flate2::read::ZlibDecoder::new(compressed.as_slice()).read_to_end(&mut raw).unwrap();
    let stride = width * 3;
    assert_eq!(raw.len(), height * (1 + stride), "scanline bytes");
    let mut rgb = vec![0u8; height * stride];
    for y in 0..height {
        let filter = raw[y * (1 + stride)];
        let line = &raw[y * (1 + stride) + 1..(y + 1) * (1 + stride)];
        for i in 0..stride {
            let left = if i >= 3 { i32::from(rgb[y * stride + i - 3]) } else { 0 };
            let up = if y > 0 { i32::from(rgb[(y - 1) * stride + i]) } else { 0 };
            let up_left =
                if y > 0 && i >= 3 { i32::from(rgb[(y - 1) * stride + i - 3]) } else { 0 };
            let predictor = match filter {
                0 => 0,
                1 => left,
                2 => up,
                3 => (left + up) / 2,
                4 => {
                    let estimate = left + up - up_left;
                    let (a, b, c) = (
                        (estimate - left).abs(),
                        (estimate - up).abs(),
                        (estimate - up_left).abs(),
                    );
                    if a <= b && a <= c {
                        left
                    } else if b <= c {
                        up
                    } else {
                        up_left
                    }
                }
                other => panic!("unknown PNG filter {other}"),
            };
            rgb[y * stride + i] = (i32::from(line[i]) + predictor) as u8;
        }
    }
    Picture { width, height, rgb }
}

#[test]
fn line_plot_svg_has_title_series_names_and_axis_labels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("curves.svg");
    line_plot(&path, "Training return", "environment steps", "mean return", &curves()).unwrap();
    let svg = fs::read_to_string(&path).unwrap();
    let texts = svg_texts(&svg);
    for text in
        ["Training return", "environment steps", "mean return", "self-play", "RPG adversary"]
    {
        assert!(texts.iter().any(|t| t == text), "SVG lacks {text:?} in {texts:?}");
    }
    assert!(!svg.contains("NaN") && !svg.contains("inf"), "non-finite points leaked into the SVG");
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "temporary file left behind");
}

#[test]
fn line_plot_png_decodes_and_is_not_blank() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("curves.png");
    line_plot(&path, "Training return", "steps", "return", &curves()).unwrap();
    let picture = decode_png(&fs::read(&path).unwrap());
    assert_eq!((picture.width as u32, picture.height as u32), LINE_PLOT_SIZE);
    assert_eq!(picture.pixel(0, 0), WHITE, "background");
    assert!(picture.distinct_colours() > 20, "the picture looks blank");
    // The series colours were drawn (the legend and lines use them unblended somewhere).
    for colour in &PALETTE[..2] {
        assert!(picture.rgb.chunks(3).any(|p| p == [colour.0, colour.1, colour.2]), "{colour:?}");
    }
}

#[test]
fn heatmap_svg_has_title_labels_and_two_decimal_values() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crossplay.svg");
    heatmap(&path, "Cross-play", &agents("rpg-", 3), &agents("sp-", 3), &grid()).unwrap();
    let texts = svg_texts(&fs::read_to_string(&path).unwrap());
    for text in ["Cross-play", "rpg-0", "rpg-2", "sp-1", "seat-0 agent", "seat-1 agent"] {
        assert!(texts.iter().any(|t| t == text), "SVG lacks {text:?} in {texts:?}");
    }
    // The title comes first, then one annotation per cell, row by row.
    let cells = ["1.00", "0.25", "-0.50", "0.13", "0.87", "0.33", "NaN", "0.00", "1.50"];
    assert_eq!(texts[1..10], cells, "cell annotations in {texts:?}");
    // The colour bar is labelled with the value range's ends.
    assert!(texts[10..].iter().any(|t| t == "-0.50") && texts.last().is_some_and(|t| t == "1.50"));
}

#[test]
fn heatmap_png_decodes_at_the_layout_size_and_is_not_blank() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crossplay.png");
    let (rows, cols) = (agents("seat0-agent-", 3), agents("a", 3));
    heatmap(&path, "Cross-play", &rows, &cols, &grid()).unwrap();
    let picture = decode_png(&fs::read(&path).unwrap());
    let layout = HeatmapLayout::new("Cross-play", &rows, &cols, 3, 3).unwrap();
    assert_eq!((picture.width as u32, picture.height as u32), layout.size);
    assert!(picture.distinct_colours() > 20, "the picture looks blank");
    // Each cell, sampled near its corner (clear of the annotation), has its value's colour.
    let values = grid();
    let scale = ColourScale::of(&values);
    for ((row, col), &value) in values.indexed_iter() {
        let x = layout.origin.0 + col as i32 * layout.cell + 4;
        let y = layout.origin.1 + row as i32 * layout.cell + 4;
        let expected = scale.colour(value);
        assert_eq!(picture.pixel(x as usize, y as usize), expected, "cell ({row}, {col})");
    }
}

#[test]
fn unsupported_extensions_are_rejected_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["plot.jpg", "plot", "plot.svg.txt"] {
        let path = dir.path().join(name);
        let error = line_plot(&path, "t", "x", "y", &curves()).unwrap_err();
        assert!(matches!(error, PlotError::UnsupportedFormat { .. }), "{error}");
        assert!(error.to_string().contains(name), "{error}");
        let error = heatmap(&path, "t", &agents("r", 3), &agents("c", 3), &grid()).unwrap_err();
        assert!(matches!(error, PlotError::UnsupportedFormat { .. }), "{error}");
    }
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn upper_case_extensions_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("curves.SVG");
    line_plot(&path, "t", "x", "y", &curves()).unwrap();
    assert!(path.exists());
}

#[test]
fn empty_or_wholly_non_finite_series_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("curves.svg");
    let error = line_plot(&path, "t", "x", "y", &[]).unwrap_err();
    assert!(matches!(error, PlotError::NoSeries { .. }), "{error}");
    assert!(error.to_string().contains("curves.svg"), "{error}");
    let hollow =
        [Series { name: "nan".into(), points: vec![(f64::NAN, 1.0), (0.0, f64::NEG_INFINITY)] }];
    let error = line_plot(&path, "t", "x", "y", &hollow).unwrap_err();
    assert!(matches!(error, PlotError::NoFinitePoints { .. }), "{error}");
    assert!(!path.exists());
}

#[test]
fn single_point_and_constant_series_still_plot() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flat.png");
    let flat = [
        Series { name: "one point".into(), points: vec![(3.0, 2.0)] },
        Series { name: "constant".into(), points: vec![(3.0, 2.0), (3.0, 2.0)] },
    ];
    line_plot(&path, "flat", "x", "y", &flat).unwrap();
    assert!(decode_png(&fs::read(&path).unwrap()).distinct_colours() > 20);
}

#[test]
fn heatmap_label_and_shape_mismatches_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("grid.svg");
    let error = heatmap(&path, "t", &agents("r", 2), &agents("c", 3), &grid()).unwrap_err();
    assert!(matches!(error, PlotError::Shape { expected: 3, found: 2, .. }), "{error}");
    assert!(error.to_string().contains("row labels") && error.to_string().contains("grid.svg"));
    let error = heatmap(&path, "t", &agents("r", 3), &agents("c", 4), &grid()).unwrap_err();
    assert!(matches!(error, PlotError::Shape { expected: 3, found: 4, .. }), "{error}");
    assert!(error.to_string().contains("column labels"));
    let empty = Array2::<f64>::zeros((0, 2));
    let error = heatmap(&path, "t", &[], &agents("c", 2), &empty).unwrap_err();
    assert!(matches!(error, PlotError::EmptyGrid { rows: 0, cols: 2, .. }), "{error}");
    assert!(!path.exists());
}

#[test]
fn a_failed_write_leaves_no_file_behind() {
    let dir = tempfile::tempdir().unwrap();
    // The target is a non-empty directory, so the final rename must fail after the
    // picture has been fully rendered into the temporary file.
    for name in ["blocked.svg", "blocked.png"] {
        let target = dir.path().join(name);
        fs::create_dir(&target).unwrap();
        fs::write(target.join("keep"), b"x").unwrap();
        let error = line_plot(&target, "t", "x", "y", &curves()).unwrap_err();
        assert!(matches!(error, PlotError::Write(_)), "{error}");
        assert!(error.to_string().contains(name), "{error}");
        let error = heatmap(&target, "t", &agents("r", 3), &agents("c", 3), &grid()).unwrap_err();
        assert!(matches!(error, PlotError::Write(_)), "{error}");
    }
    let mut left: Vec<String> = fs::read_dir(dir.path())
        .unwrap()
        .map(|entry| entry.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["blocked.png", "blocked.svg"], "a temporary file was left behind");
    // A missing directory fails before anything is created.
    for name in ["plot.png", "plot.svg"] {
        let missing = dir.path().join("no-such-dir").join(name);
        let error = line_plot(&missing, "t", "x", "y", &curves()).unwrap_err();
        assert!(error.to_string().contains(&missing.display().to_string()), "{error}");
    }
}

#[test]
fn an_existing_plot_is_replaced_whole() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("grid.svg");
    fs::write(&path, "old contents").unwrap();
    heatmap(&path, "Fresh", &agents("r", 3), &agents("c", 3), &grid()).unwrap();
    let svg = fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Fresh"), "{}", &svg[..40.min(svg.len())]);
}

#[test]
fn colour_scale_maps_range_ends_to_viridis_ends() {
    let scale = ColourScale::of(&grid());
    assert_eq!(scale, ColourScale { low: -0.5, high: 1.5 });
    assert_eq!(scale.colour(-0.5), RGBColor(68, 1, 84));
    assert_eq!(scale.colour(1.5), RGBColor(253, 231, 37));
    assert_eq!(scale.colour(f64::NAN), NON_FINITE_CELL);
    // Halfway is the middle anchor exactly (8 intervals, the 4th anchor).
    assert_eq!(scale.colour(0.5), RGBColor(33, 144, 141));
    // Halfway between the first two anchors, rounded.
    assert_eq!(viridis(0.0625), RGBColor(70, 23, 103));
    let flat = ColourScale::of(&array![[2.0, 2.0]]);
    assert_eq!(flat, ColourScale { low: 1.5, high: 2.5 });
    assert_eq!(annotation_colour(RGBColor(68, 1, 84)), &WHITE);
    assert_eq!(annotation_colour(RGBColor(253, 231, 37)), &BLACK);
}

#[test]
fn markup_and_non_ascii_text_are_safe() {
    let dir = tempfile::tempdir().unwrap();
    // Greek is in the embedded subset; the CJK character is not and draws as a box.
    let title = "return <α & β> für 中";
    let labels = vec!["σ-agent".to_string(), "ü".to_string()];
    let values = array![[0.5, 1.0], [f64::INFINITY, -2.0]];
    for name in ["odd.svg", "odd.png"] {
        let path = dir.path().join(name);
        heatmap(&path, title, &labels, &labels, &values).unwrap();
        line_plot(
            &path,
            title,
            "α",
            "β",
            &[Series { name: title.into(), points: vec![(0.0, 1.0)] }],
        )
        .unwrap();
    }
    let svg = fs::read_to_string(dir.path().join("odd.svg")).unwrap();
    assert!(svg.contains("return &lt;α &amp; β&gt; für 中"), "title not escaped");
}

#[test]
fn the_legend_goes_where_the_curves_are_not() {
    let plot_of = |points: Vec<(f64, f64)>| {
        let finite = vec![points.clone()];
        let bounds = Bounds::of(points.iter()).unwrap();
        LinePlot {
            title: "",
            x_label: "",
            y_label: "",
            series: &[],
            finite: &finite,
            bands: &[],
            traces: &[],
            bounds,
        }
        .legend_corner()
    };
    let rising: Vec<(f64, f64)> = (0..100).map(|i| (f64::from(i), f64::from(i))).collect();
    let falling: Vec<(f64, f64)> = (0..100).map(|i| (f64::from(i), -f64::from(i))).collect();
    // High, a dip on the right, high again: only the lower left is clear.
    let high_then_low: Vec<(f64, f64)> =
        (0..100).map(|i| (f64::from(i), if (50..80).contains(&i) { 0.0 } else { 1.0 })).collect();
    assert_eq!(plot_of(rising), Corner::UpperLeft);
    assert_eq!(plot_of(falling), Corner::UpperRight);
    assert_eq!(plot_of(high_then_low), Corner::LowerLeft);
}

#[test]
fn tick_labels_are_short() {
    let cases = [
        (0.0, "0"),
        (-0.0, "0"),
        (0.45, "0.45"),
        (0.05, "0.05"),
        (12.5, "12.5"),
        (2500.0, "2500"),
        (25_000.0, "25k"),
        (1.0e6, "1M"),
        (2.5e6, "2.5M"),
        (-3.25e9, "-3.25G"),
        (0.0002, "2.0e-4"),
        (-5.551115123125783e-17, "0"),
    ];
    for (value, expected) in cases {
        assert_eq!(tick_label(value), expected, "tick at {value}");
    }
}

#[test]
fn bounds_cover_the_finite_points_with_padding() {
    let points = [(0.0, 1.0), (10.0, 3.0)];
    let bounds = Bounds::of(points.iter()).unwrap();
    assert_eq!(bounds.x, (0.0, 10.0));
    assert!((bounds.y.0 - 0.9).abs() < 1e-12 && (bounds.y.1 - 3.1).abs() < 1e-12);
    let single = Bounds::of([(4.0, -20.0)].iter()).unwrap();
    assert_eq!(single, Bounds { x: (3.5, 4.5), y: (-21.0, -19.0) });
    assert_eq!(Bounds::of([].iter()), None);
}

/// Pixels within `tolerance` of `colour` in every channel.
fn pixels_near(picture: &Picture, colour: (f64, f64, f64), tolerance: f64) -> usize {
    picture
        .rgb
        .chunks(3)
        .filter(|p| {
            (f64::from(p[0]) - colour.0).abs() <= tolerance
                && (f64::from(p[1]) - colour.1).abs() <= tolerance
                && (f64::from(p[2]) - colour.2).abs() <= tolerance
        })
        .count()
}

#[test]
fn traces_are_thin_lines_in_their_series_colour_and_the_axes_cover_them() {
    let dir = tempfile::tempdir().unwrap();
    let series = [Series { name: "mean".into(), points: vec![(0.0, 0.0), (10.0, 1.0)] }];
    let traces = [
        Trace { series: 0, points: vec![(0.0, -1.0), (10.0, 0.5)] },
        Trace { series: 0, points: vec![(0.0, 1.0), (10.0, 5.0)] },
    ];
    // Pixels of the first palette colour's hue (blue well above red), at any lightness: the
    // lines are anti-aliased, so their pixels are blends of it with the white behind.
    let bluish = |path: &Path| {
        let picture = decode_png(&fs::read(path).unwrap());
        picture.rgb.chunks(3).filter(|p| i32::from(p[2]) - i32::from(p[0]) > 30).count()
    };
    let with = dir.path().join("with.png");
    line_plot_with_traces(&with, "t", "x", "y", &series, &[], &traces).unwrap();
    let without = dir.path().join("without.png");
    line_plot(&without, "t", "x", "y", &series).unwrap();
    let (drawn, plain) = (bluish(&with), bluish(&without));
    // Two thin lines across the plot's width (about 850 pixels each), no fill.
    assert!(drawn > plain + 1_000 && drawn < plain + 8_000, "traces {drawn}, without {plain}");
    // The axes reach the highest trace (5.0), not only the series (1.0).
    let svg = dir.path().join("with.svg");
    line_plot_with_traces(&svg, "t", "x", "y", &series, &[], &traces).unwrap();
    let texts = svg_texts(&fs::read_to_string(&svg).unwrap());
    assert!(texts.iter().any(|t| t == "5" || t == "5.0"), "{texts:?}");
    // Traces have no legend entry: the legend names the series only.
    assert_eq!(texts.iter().filter(|t| t.as_str() == "mean").count(), 1);
}

#[test]
fn bands_are_shaded_in_their_series_colour_behind_the_lines() {
    let dir = tempfile::tempdir().unwrap();
    let series = [Series { name: "mean".into(), points: vec![(0.0, 0.0), (10.0, 1.0)] }];
    let band = Band { series: 0, points: vec![(0.0, -1.0, 1.0), (10.0, 0.0, 2.0)] };
    // The band's fill: the first palette colour at the band opacity over white, by hand.
    let c = PALETTE[0];
    let blend = |ch: u8| 255.0 * (1.0 - 0.18) + f64::from(ch) * 0.18;
    let shade = (blend(c.0), blend(c.1), blend(c.2));
    let with = dir.path().join("with.png");
    line_plot_with_bands(&with, "t", "x", "y", &series, std::slice::from_ref(&band)).unwrap();
    let shaded = pixels_near(&decode_png(&fs::read(&with).unwrap()), shade, 3.0);
    let without = dir.path().join("without.png");
    line_plot(&without, "t", "x", "y", &series).unwrap();
    let plain = pixels_near(&decode_png(&fs::read(&without).unwrap()), shade, 3.0);
    // The band is a parallelogram of a third of the plot's height: many thousand pixels.
    assert!(shaded > 20_000 && plain < 500, "shaded {shaded}, without band {plain}");
    // The axes cover the band, not only the line: its top (2.0) is on the y axis.
    let svg = dir.path().join("with.svg");
    line_plot_with_bands(&svg, "t", "x", "y", &series, &[band]).unwrap();
    let texts = svg_texts(&fs::read_to_string(&svg).unwrap());
    assert!(texts.iter().any(|t| t == "2" || t == "2.0"), "{texts:?}");
}

#[test]
fn bar_heights_are_proportional_to_their_values() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bars.png");
    let groups = vec!["AD".to_string(), "AD-RPG".to_string()];
    let kinds = [
        Bars { name: "self-play".into(), values: vec![(1.0, 0.9, 1.1), (1.0, 0.8, 1.2)] },
        Bars {
            name: "cross-play".into(),
            values: vec![(0.5, f64::NAN, f64::NAN), (0.5, 0.4, 0.6)],
        },
    ];
    bar_chart(&path, "SP and XP", "return", &groups, &kinds).unwrap();
    let picture = decode_png(&fs::read(&path).unwrap());
    let count =
        |c: RGBColor| pixels_near(&picture, (f64::from(c.0), f64::from(c.1), f64::from(c.2)), 0.0);
    let (tall, short) = (count(PALETTE[0]), count(PALETTE[1]));
    // Equal widths from zero, heights 1.0 and 0.5 (less the whiskers drawn over them, plus
    // two equal legend squares): twice the pixels.
    let ratio = tall as f64 / short as f64;
    assert!((1.7..2.3).contains(&ratio), "{tall} vs {short} pixels: ratio {ratio}");
    let svg = dir.path().join("bars.svg");
    bar_chart(&svg, "SP and XP", "return", &groups, &kinds).unwrap();
    let texts = svg_texts(&fs::read_to_string(&svg).unwrap());
    for text in ["SP and XP", "return", "AD", "AD-RPG", "self-play", "cross-play"] {
        assert!(texts.iter().any(|t| t == text), "SVG lacks {text:?} in {texts:?}");
    }
    let wrong = [Bars { name: "x".into(), values: vec![(1.0, 1.0, 1.0)] }];
    let error = bar_chart(&svg, "t", "y", &groups, &wrong).unwrap_err();
    assert!(matches!(error, PlotError::Shape { .. }) && error.to_string().contains("bars.svg"));
}

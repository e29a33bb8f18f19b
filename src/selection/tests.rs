//! Tests of the `select` stage as a whole: parameters, input checks, extremes, alignment.

use super::*;

/// A synthetic database of travelling humps: member n is a Gaussian hump of amplitude `amps[n]`
/// on water of depth `BASE`, moving at `SPEED` along x and delayed by `delays[n]` frames.
struct Db {
    h: Vec<f64>,
    d: Vec<f64>,
    times: Vec<f64>,
    series: Vec<Vec<f64>>,
    heights: Vec<f32>,
    nx: usize,
}

const BASE: f64 = 0.2;
const SPEED: f64 = 1.5;
const DT: f64 = 1.0 / 60.0;
const SECTION: f64 = 1.5;

fn hump(x: f64, t: f64, amp: f64, delay: f64) -> f64 {
    let r = (x - SPEED * (t - delay)) / 0.2;
    BASE + amp * (-r * r).exp()
}

impl Db {
    fn travelling(amps: &[f64], delays: &[usize]) -> Db {
        let n = amps.len();
        let nt = 120;
        let nx = 61; // x = 0, 0.05, ..., 3
        let times: Vec<f64> = (0..nt).map(|f| f as f64 * DT).collect();
        let series: Vec<Vec<f64>> = (0..n)
            .map(|m| {
                times
                    .iter()
                    .map(|&t| hump(SECTION, t, amps[m], delays[m] as f64 * DT))
                    .collect()
            })
            .collect();
        let h = series
            .iter()
            .map(|s| s.iter().cloned().fold(f64::NEG_INFINITY, f64::max))
            .collect();
        let mut heights = Vec::with_capacity(n * nt * nx);
        for m in 0..n {
            for &t in &times {
                for a in 0..nx {
                    heights.push(hump(a as f64 * 0.05, t, amps[m], delays[m] as f64 * DT) as f32);
                }
            }
        }
        // Eq. 5 costs N² · T · nx; wide test databases use a cheap stand-in with the same
        // structure (zero diagonal, row-normalised, larger for more different members).
        let d = if n <= 16 {
            dissimilarity_of(&heights, n)
        } else {
            stand_in_dissimilarity(amps, delays)
        };
        Db {
            h,
            d,
            times,
            series,
            heights,
            nx,
        }
    }

    fn inputs(&self) -> Inputs<'_> {
        Inputs {
            section_heights: &self.h,
            dissimilarity: &self.d,
            times: &self.times,
            section_series: &self.series,
            heights: &self.heights,
            nx: self.nx,
        }
    }
}

/// Eq. 5 on the height fields: squared distance, each row normalised by its maximum.
fn dissimilarity_of(heights: &[f32], n: usize) -> Vec<f64> {
    let per = heights.len() / n;
    let mut d = vec![0.0; n * n];
    for a in 0..n {
        for b in 0..n {
            d[a * n + b] = (0..per)
                .map(|k| (heights[a * per + k] as f64 - heights[b * per + k] as f64).powi(2))
                .sum();
        }
        let max = d[a * n..(a + 1) * n].iter().cloned().fold(0.0, f64::max);
        if max > 0.0 {
            for b in 0..n {
                d[a * n + b] /= max;
            }
        }
    }
    d
}

fn stand_in_dissimilarity(amps: &[f64], delays: &[usize]) -> Vec<f64> {
    let n = amps.len();
    let mut d = vec![0.0; n * n];
    for a in 0..n {
        for b in 0..n {
            let dt = delays[a] as f64 - delays[b] as f64;
            d[a * n + b] = (amps[a] - amps[b]).powi(2) + (0.01 * dt).powi(2);
        }
        let max = d[a * n..(a + 1) * n].iter().cloned().fold(0.0, f64::max);
        if max > 0.0 {
            for b in 0..n {
                d[a * n + b] /= max;
            }
        }
    }
    d
}

fn params(target: Target, slices: usize) -> SelectParams {
    SelectParams {
        slices,
        fixed_slice: 1.min(slices - 1),
        ..SelectParams::new(SECTION, target)
    }
}

fn members(sel: &Selection) -> Vec<usize> {
    sel.slices.iter().map(|s| s.member).collect()
}

fn five() -> Db {
    Db::travelling(&[0.05, 0.1, 0.15, 0.2, 0.25], &[0, 3, 6, 9, 12])
}

#[test]
fn params_parse_with_documented_defaults() {
    let p: SelectParams =
        toml::from_str("section = 1.5\ntarget = { preset = \"flat\", height = 0.4 }").unwrap();
    assert_eq!(p, SelectParams::new(1.5, Target::Flat { height: 0.4 }));
    assert_eq!(p.width, 1.0);
    assert_eq!(p.slices, 10);
    assert_eq!(p.alpha, 0.7);
    assert_eq!(p.fixed_slice, 1);
    assert_eq!(p.method, Method::Greedy);
    assert_eq!(p.align, Align::None);
    assert_eq!(p.arrival_fraction, 0.5);
    assert!(p.validate().is_ok());

    let full = "section = 2\nwidth = 3\nslices = 4\nalpha = 1\nfixed_slice = 0\n\
                method = \"optimal\"\nalign = \"arrival\"\narrival_fraction = 1\n\
                target = { points = [[0, 0.1], [3, 0.2]] }";
    let p: SelectParams = toml::from_str(full).unwrap();
    assert_eq!(p.method, Method::Optimal);
    assert_eq!(p.align, Align::Arrival);
    let back: SelectParams = toml::from_str(&toml::to_string(&p).unwrap()).unwrap();
    assert_eq!(back, p);

    for (src, want) in [
        (
            "section = 1\ntarget = { preset = \"flat\", height = 1 }\nalfa = 1",
            "unknown field `alfa`",
        ),
        (
            "target = { preset = \"flat\", height = 1 }",
            "missing field `section`",
        ),
        ("section = 1", "missing field `target`"),
        (
            "section = 1\nmethod = \"best\"\ntarget = { preset = \"flat\", height = 1 }",
            "unknown variant `best`",
        ),
    ] {
        let e = toml::from_str::<SelectParams>(src).unwrap_err().to_string();
        assert!(e.contains(want), "{src}: {e}");
    }
}

#[test]
fn validation_names_the_bad_key() {
    let ok = params(Target::Flat { height: 0.3 }, 10);
    let cases: Vec<(SelectParams, &str)> = vec![
        (
            SelectParams {
                section: f64::NAN,
                ..ok.clone()
            },
            "section",
        ),
        (
            SelectParams {
                width: 0.0,
                ..ok.clone()
            },
            "width",
        ),
        (
            SelectParams {
                slices: 0,
                ..ok.clone()
            },
            "slices",
        ),
        (
            SelectParams {
                slices: MAX_SLICES + 1,
                ..ok.clone()
            },
            "slices",
        ),
        (
            SelectParams {
                alpha: 1.5,
                ..ok.clone()
            },
            "alpha",
        ),
        (
            SelectParams {
                alpha: -0.1,
                ..ok.clone()
            },
            "alpha",
        ),
        (
            SelectParams {
                fixed_slice: 10,
                ..ok.clone()
            },
            "fixed_slice",
        ),
        (
            SelectParams {
                arrival_fraction: 0.0,
                ..ok.clone()
            },
            "arrival_fraction",
        ),
        (
            SelectParams {
                arrival_fraction: 1.1,
                ..ok.clone()
            },
            "arrival_fraction",
        ),
        (
            SelectParams {
                target: Target::Points(vec![[1.0, 0.1], [0.0, 0.2]]),
                ..ok.clone()
            },
            "target.points[1]",
        ),
        (
            // Finite parameters whose interpolation overflows.
            SelectParams {
                target: Target::Ramp {
                    from: -1e308,
                    to: 1e308,
                },
                ..ok.clone()
            },
            "target",
        ),
    ];
    for (p, path) in cases {
        assert_eq!(p.validate().unwrap_err().path, path, "{p:?}");
    }
    // k ≥ L is reported through select as well, with a message that says what to do.
    let db = five();
    let e = select(
        &SelectParams {
            fixed_slice: 10,
            ..ok
        },
        &db.inputs(),
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SelectError::Params(_)));
    assert!(
        msg.contains("fixed_slice") && msg.contains("less than slices (10)"),
        "{msg}"
    );
}

#[test]
fn slice_positions_span_the_width() {
    let mut p = params(Target::Flat { height: 0.3 }, 5);
    p.width = 2.0;
    assert_eq!(p.slice_positions(), vec![0.0, 0.5, 1.0, 1.5, 2.0]);
    p.slices = 1;
    assert_eq!(p.slice_positions(), vec![1.0]);
    p.slices = 2;
    assert_eq!(p.slice_positions(), vec![0.0, 2.0]);
    p.target = Target::Ramp { from: 0.1, to: 0.3 };
    assert_eq!(p.targets(), vec![0.1, 0.3]);
}

#[test]
fn reported_terms_add_up_to_the_objective() {
    let db = five();
    let target = Target::Bump {
        base: 0.28,
        peak: 0.42,
        center: 0.5,
        width: 0.6,
    };
    for method in [Method::Greedy, Method::Optimal] {
        for alpha in [0.0, 0.4, 0.7, 1.0] {
            let p = SelectParams {
                method,
                alpha,
                ..params(target.clone(), 10)
            };
            let sel = select(&p, &db.inputs()).unwrap();
            let sum: f64 = sel
                .slices
                .iter()
                .map(|s| alpha * s.shape_term + (1.0 - alpha) * s.neighbour_term)
                .sum();
            assert_eq!(sel.objective, sum);
            assert_eq!(sel.method, method);
            assert_eq!(sel.alpha, alpha);
            for (i, s) in sel.slices.iter().enumerate() {
                assert_eq!(s.height, db.h[s.member]);
                assert_eq!(s.target, p.targets()[i]);
                assert_eq!(s.shift, 0.0);
                assert!((0.0..=1.0).contains(&s.shape_term));
            }
        }
    }
}

#[test]
fn optimal_objective_is_at_least_greedy_on_the_database() {
    let db = five();
    for alpha in [0.2, 0.5, 0.7, 0.9] {
        for k in 0..10 {
            let p = SelectParams {
                alpha,
                fixed_slice: k,
                ..params(
                    Target::Ramp {
                        from: 0.22,
                        to: 0.46,
                    },
                    10,
                )
            };
            let g = select(&p, &db.inputs()).unwrap();
            let o = select(
                &SelectParams {
                    method: Method::Optimal,
                    ..p
                },
                &db.inputs(),
            )
            .unwrap();
            assert!(
                o.objective >= g.objective - 1e-12,
                "{} < {}",
                o.objective,
                g.objective
            );
        }
    }
}

#[test]
fn alpha_one_follows_the_target_and_lower_alpha_evens_neighbours() {
    // H = BASE + amp: 0.25, 0.30, 0.35, 0.40, 0.45; a ramp over 5 slices hits each exactly.
    let db = five();
    let p = SelectParams {
        alpha: 1.0,
        ..params(
            Target::Ramp {
                from: 0.25,
                to: 0.45,
            },
            5,
        )
    };
    let sel = select(&p, &db.inputs()).unwrap();
    assert_eq!(members(&sel), vec![0, 1, 2, 3, 4]);
    assert!(sel.metrics.peak_error < 1e-12);
    // α = 0 keeps every neighbour identical: the seam between slices vanishes.
    for method in [Method::Greedy, Method::Optimal] {
        let p0 = SelectParams {
            alpha: 0.0,
            method,
            ..p.clone()
        };
        let s0 = select(&p0, &db.inputs()).unwrap();
        let m = members(&s0);
        assert!(m.iter().all(|&x| x == m[0]), "{m:?}");
        assert_eq!(s0.metrics.seam, 0.0);
        assert!(s0.metrics.peak_error > sel.metrics.peak_error);
    }
}

#[test]
fn extremes() {
    let db = five();
    let inp = db.inputs();
    // Target above every H: the highest member everywhere (α = 1); below: the lowest.
    for (height, want) in [(2.0, 4), (-1.0, 0)] {
        for method in [Method::Greedy, Method::Optimal] {
            let p = SelectParams {
                alpha: 1.0,
                method,
                ..params(Target::Flat { height }, 6)
            };
            assert_eq!(members(&select(&p, &inp).unwrap()), vec![want; 6]);
        }
    }
    // L = 1 sits at the middle and needs fixed_slice 0.
    let p = SelectParams {
        slices: 1,
        fixed_slice: 0,
        ..params(Target::Ramp { from: 0.0, to: 0.7 }, 1)
    };
    let sel = select(&p, &inp).unwrap();
    assert_eq!(sel.slices.len(), 1);
    assert_eq!(sel.slices[0].z, 0.5);
    assert_eq!(sel.slices[0].member, 2); // T = 0.35 = H_2
    assert_eq!(sel.slices[0].neighbour_term, 0.0);
    assert_eq!(sel.metrics.seam, 0.0);
    assert!(
        select(
            &SelectParams {
                fixed_slice: 1,
                ..p
            },
            &inp
        )
        .is_err()
    );

    // L = 200, both methods, with alignment.
    for method in [Method::Greedy, Method::Optimal] {
        let p = SelectParams {
            method,
            align: Align::Arrival,
            ..params(
                Target::Ramp {
                    from: 0.25,
                    to: 0.45,
                },
                200,
            )
        };
        let sel = select(&p, &inp).unwrap();
        assert_eq!(sel.slices.len(), 200);
        let m = members(&sel);
        assert!(m.windows(2).all(|w| w[0] <= w[1]), "monotone ramp: {m:?}");
        assert_eq!((m[0], m[199]), (0, 4));
    }
}

#[test]
fn degenerate_databases() {
    // N = 1: every slice gets member 0, whatever the target.
    let one = Db::travelling(&[0.1], &[0]);
    for method in [Method::Greedy, Method::Optimal] {
        let p = SelectParams {
            method,
            align: Align::Arrival,
            ..params(Target::Ramp { from: 0.0, to: 1.0 }, 7)
        };
        let sel = select(&p, &one.inputs()).unwrap();
        assert_eq!(members(&sel), vec![0; 7]);
        assert!(sel.slices.iter().all(|s| s.shift == 0.0));
        assert_eq!(sel.metrics.seam, 0.0);
        // One member is always the worst fit too: S_h = 0 unless it hits T exactly.
        assert!(sel.slices.iter().all(|s| s.shape_term == 0.0));
    }
    // Identical members: D is all zeros, every H equal, every S_h = 1; ties → member 0.
    let same = Db::travelling(&[0.1; 4], &[5; 4]);
    assert!(same.d.iter().all(|&x| x == 0.0));
    for method in [Method::Greedy, Method::Optimal] {
        for alpha in [0.0, 0.7, 1.0] {
            for target in [
                Target::Flat { height: same.h[0] },
                Target::Flat { height: 0.9 },
            ] {
                let p = SelectParams {
                    method,
                    alpha,
                    ..params(target, 5)
                };
                let sel = select(&p, &same.inputs()).unwrap();
                assert_eq!(members(&sel), vec![0; 5]);
            }
        }
    }
    let p = params(Target::Flat { height: same.h[0] }, 5);
    let sel = select(&p, &same.inputs()).unwrap();
    assert!(sel.slices.iter().all(|s| s.shape_term == 1.0));
    // All H equal but members differ in timing: the neighbour term decides, still member 0.
    let timed = Db::travelling(&[0.1; 3], &[0, 10, 20]);
    let sel = select(&params(Target::Flat { height: 0.5 }, 4), &timed.inputs()).unwrap();
    assert_eq!(members(&sel), vec![0; 4]);
}

#[test]
fn arrival_alignment_recovers_known_offsets_and_reduces_error_and_seams() {
    // Members reach the section at different instants (delays in frames); the ramp makes
    // α = 1 choose members 0..4 left to right, so the wave never forms the ramp at one instant.
    let delays = [0, 12, 5, 20, 8];
    let db = Db::travelling(&[0.05, 0.1, 0.15, 0.2, 0.25], &delays);
    let base = SelectParams {
        alpha: 1.0,
        ..params(
            Target::Ramp {
                from: 0.25,
                to: 0.45,
            },
            5,
        )
    };
    let none = select(&base, &db.inputs()).unwrap();
    let aligned = select(
        &SelectParams {
            align: Align::Arrival,
            ..base.clone()
        },
        &db.inputs(),
    )
    .unwrap();
    assert_eq!(members(&none), vec![0, 1, 2, 3, 4]);
    assert_eq!(members(&aligned), members(&none));
    assert_eq!(aligned.align, Align::Arrival);
    // Reference: the fixed slice 1 (member 1, delay 12).
    for (i, s) in aligned.slices.iter().enumerate() {
        let want = (delays[i] as f64 - 12.0) * DT;
        assert!(
            (s.shift - want).abs() < 1e-12,
            "slice {i}: {} vs {want}",
            s.shift
        );
    }
    // Every member on the same clock (what a member passed through between slices plays at).
    assert!(none.member_shifts.is_empty());
    assert_eq!(aligned.member_shifts.len(), 5);
    for (m, &shift) in aligned.member_shifts.iter().enumerate() {
        assert!(
            (shift - (delays[m] as f64 - 12.0) * DT).abs() < 1e-12,
            "member {m}: {shift}"
        );
    }
    // Aligned, every slice peaks together at the reference's peak frame (60 + 12): the shape is
    // met at one instant, to rounding.
    assert!(aligned.metrics.simultaneous_error < 1e-12);
    assert!((aligned.metrics.simultaneous_time - 72.0 * DT).abs() < 1e-12);
    assert!(none.metrics.simultaneous_error > 0.05, "{:?}", none.metrics);
    // Seams: aligned neighbours differ only in amplitude, unaligned also in position.
    assert!(
        aligned.metrics.seam < 0.5 * none.metrics.seam,
        "{:?} vs {:?}",
        aligned.metrics,
        none.metrics
    );
    assert_eq!(aligned.metrics.peak_error, none.metrics.peak_error);

    // The peak definition (fraction 1) gives the same offsets on these symmetric humps.
    let peak = select(
        &SelectParams {
            align: Align::Arrival,
            arrival_fraction: 1.0,
            ..base
        },
        &db.inputs(),
    )
    .unwrap();
    for (a, b) in peak.slices.iter().zip(&aligned.slices) {
        assert!((a.shift - b.shift).abs() < 1e-12);
    }
}

#[test]
fn metrics_match_hand_values() {
    // Two members, three frames, two columns; slices take member 0 then member 1.
    let h = [1.0, 3.0];
    let d = [0.0, 1.0, 1.0, 0.0];
    let times = [0.0, 1.0, 2.0];
    let series = vec![vec![0.0, 1.0, 0.5], vec![0.0, 2.0, 3.0]];
    let heights: Vec<f32> = vec![
        0.0, 0.0, 1.0, 1.0, 0.5, 0.5, // member 0, frames 0..3
        0.0, 0.0, 2.0, 4.0, 3.0, 3.0, // member 1
    ];
    let inputs = Inputs {
        section_heights: &h,
        dissimilarity: &d,
        times: &times,
        section_series: &series,
        heights: &heights,
        nx: 2,
    };
    let m = metrics(&inputs, &[0, 1], &[1.0, 2.0], &[0.0, 0.0]);
    // Peak: errors 0 and 1 → sqrt(1/2).
    assert!((m.peak_error - 0.5f64.sqrt()).abs() < 1e-15);
    // Frame 1: errors 0, 0 → 0 at t = 1.
    assert_eq!(m.simultaneous_error, 0.0);
    assert_eq!(m.simultaneous_time, 1.0);
    // Seam: frame 0: 0; frame 1: |1-2| + |1-4| = 4; frame 2: 2.5 + 2.5 = 5 → 9 / (3·1·2).
    assert!((m.seam_field - 1.5).abs() < 1e-15);
    // Section seam: |0-0| + |1-2| + |0.5-3| = 3.5 over 3 frames and 1 pair.
    assert!((m.seam - 3.5 / 3.0).abs() < 1e-15);
    // Slice 1 one frame ahead (shift 1 s; at t = 2 it holds its last frame). Squared errors:
    // t = 0: 1 and 0; t = 1: 0 and 1; t = 2: 0.25 and 1. The tie goes to the earlier t.
    let m = metrics(&inputs, &[0, 1], &[1.0, 2.0], &[0.0, 1.0]);
    assert!((m.simultaneous_error - 0.5f64.sqrt()).abs() < 1e-15);
    assert_eq!(m.simultaneous_time, 0.0);
}

#[test]
fn input_errors_are_clear() {
    let db = five();
    let p = params(Target::Flat { height: 0.3 }, 4);
    let ok = db.inputs();
    let run = |i: Inputs| select(&p, &i).unwrap_err();
    assert_eq!(
        run(Inputs {
            section_heights: &[],
            ..ok
        }),
        SelectError::NoMembers
    );
    assert_eq!(run(Inputs { times: &[], ..ok }), SelectError::NoFrames);
    assert_eq!(run(Inputs { nx: 0, ..ok }), SelectError::NoColumns);
    let e = run(Inputs {
        dissimilarity: &db.d[..24],
        ..ok
    });
    assert!(
        e.to_string()
            .starts_with("dissimilarity has 24 values but 25 were expected (members × members)"),
        "{e}"
    );
    let short = vec![vec![0.0; 120]; 4];
    assert!(matches!(
        run(Inputs {
            section_series: &short,
            ..ok
        }),
        SelectError::Length { .. }
    ));
    let mut ragged = db.series.clone();
    ragged[3].pop();
    assert!(
        run(Inputs {
            section_series: &ragged,
            ..ok
        })
        .to_string()
        .contains("section_series[3] has 119 values but 120")
    );
    assert!(matches!(
        run(Inputs {
            heights: &db.heights[1..],
            ..ok
        }),
        SelectError::Length { .. }
    ));
    let mut nan_h = db.h.clone();
    nan_h[2] = f64::NAN;
    assert_eq!(
        run(Inputs {
            section_heights: &nan_h,
            ..ok
        })
        .to_string(),
        "section_heights[2] is NaN: inputs must be finite, rebuild the features"
    );
    let mut heights = db.heights.clone();
    heights[7] = f32::INFINITY;
    assert!(matches!(
        run(Inputs {
            heights: &heights,
            ..ok
        }),
        SelectError::NonFinite { index: 7, .. }
    ));
    let mut times = db.times.clone();
    times[5] = times[4];
    assert!(matches!(
        run(Inputs {
            times: &times,
            ..ok
        }),
        SelectError::TimesNotIncreasing { index: 5, .. }
    ));
}

#[test]
fn json_and_csv_carry_every_field() {
    let db = five();
    let p = SelectParams {
        align: Align::Arrival,
        method: Method::Optimal,
        ..params(
            Target::Ramp {
                from: 0.25,
                to: 0.45,
            },
            3,
        )
    };
    let mut sel = select(&p, &db.inputs()).unwrap();
    assert!(sel.member_ids.is_empty(), "the kernel knows no ids");
    sel.member_ids = (0..5).map(|n| format!("simulate[h={n}]")).collect();
    let j = to_json(&sel);
    assert_eq!(j["member_ids"][3], "simulate[h=3]");
    assert_eq!(j["method"], "optimal");
    assert_eq!(j["align"], "arrival");
    assert_eq!(j["fixed_slice"], 1);
    assert_eq!(j["alpha"], 0.7);
    assert_eq!(j["objective"], sel.objective);
    assert_eq!(j["section_heights"].as_array().unwrap().len(), 5);
    assert_eq!(j["metrics"]["seam"], sel.metrics.seam);
    assert_eq!(
        j["metrics"]["simultaneous_time"],
        sel.metrics.simultaneous_time
    );
    let s0 = &j["slices"][0];
    let keys: Vec<&str> = s0.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    let mut want = vec![
        "z",
        "target",
        "member",
        "height",
        "shape_term",
        "neighbour_term",
        "shift",
    ];
    want.sort();
    let mut got = keys.clone();
    got.sort();
    assert_eq!(got, want);
    assert_eq!(s0["member"], sel.slices[0].member);
    // Serde and the hand-written JSON agree.
    assert_eq!(serde_json::to_value(&sel).unwrap(), j);

    let csv = slices_csv(&sel);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "slice,z,target,member,member_id,height,shape_term,neighbour_term,shift"
    );
    assert_eq!(lines.len(), 4);
    let cells: Vec<&str> = lines[2].split(',').collect();
    assert_eq!(cells[0], "1");
    assert_eq!(cells[1].parse::<f64>().unwrap(), sel.slices[1].z);
    let m = sel.slices[1].member;
    assert_eq!(cells[3].parse::<usize>().unwrap(), m);
    assert_eq!(cells[4], format!("\"simulate[h={m}]\""));
    assert_eq!(cells[5].parse::<f64>().unwrap(), sel.slices[1].height);
    assert_eq!(cells[8].parse::<f64>().unwrap(), sel.slices[1].shift);

    // The Selection itself round-trips through MessagePack (the cache format).
    let bytes = rmp_serde::to_vec_named(&sel).unwrap();
    assert_eq!(rmp_serde::from_slice::<Selection>(&bytes).unwrap(), sel);
}

#[test]
fn select_is_identical_for_any_thread_count() {
    // Wide enough for the DP's parallel path (N ≥ 256) and the parallel seam sum.
    let n = 260;
    let amps: Vec<f64> = (0..n).map(|m| 0.05 + 0.2 * m as f64 / n as f64).collect();
    let delays: Vec<usize> = (0..n).map(|m| (m * 7) % 23).collect();
    let db = Db::travelling(&amps, &delays);
    let p = SelectParams {
        method: Method::Optimal,
        align: Align::Arrival,
        ..params(
            Target::Bump {
                base: 0.28,
                peak: 0.42,
                center: 0.5,
                width: 0.6,
            },
            12,
        )
    };
    let run = |threads| crate::testing::on_threads(threads, || select(&p, &db.inputs()).unwrap());
    let a = run(1);
    let b = run(2);
    assert_eq!(
        rmp_serde::to_vec(&a).unwrap(),
        rmp_serde::to_vec(&b).unwrap()
    );
}

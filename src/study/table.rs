//! The comparison table: variants told apart by their swept resolution parameters, the
//! finest of them as the reference, errors per variant, observed orders per parameter.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::metrics::{CompareError, observed_order};

/// One error column.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorColumn {
    /// Column name, with its unit as a suffix (`_m` metres, `_rel` relative, `_ratio`).
    pub name: String,
    /// What it measures, one line.
    pub meaning: String,
    /// Measured against the finest variant (so it converges to 0 and has an order).
    pub against_finest: bool,
}

/// One variant's row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Node id.
    pub node: String,
    /// Its value of each swept parameter (the table's `parameters`).
    pub values: Vec<f64>,
    /// Problem size: particles for a simulation, grid samples per frame for a field.
    pub size: u64,
    /// One value per error column; NaN where a value does not exist.
    pub errors: Vec<f64>,
}

/// The observed convergence order of one error along one parameter, the other parameters at
/// the reference's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Order {
    /// The parameter.
    pub parameter: String,
    /// The error column.
    pub error: String,
    /// Slope of log error against log parameter; `None` with fewer than two usable points.
    pub order: Option<f64>,
    /// Points (parameter value, error) it was fitted to.
    pub points: Vec<(f64, f64)>,
}

/// A comparison of resolution variants (the `compare` stage's output).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// What was compared: `front`, `heights` or `section`.
    pub metric: String,
    /// Labels of the swept parameters the variants differ in, in axis order.
    pub parameters: Vec<String>,
    /// The error columns.
    pub columns: Vec<ErrorColumn>,
    /// Node id of the reference (finest) variant.
    pub reference: String,
    /// One row per variant, in the order the engine gave them.
    pub rows: Vec<Row>,
    /// Observed orders, per parameter and error measured against the finest variant.
    pub orders: Vec<Order>,
}

/// `v` to 12 significant digits: a spacing taken as a difference of swept values
/// (0.225 − 0.2 = 0.024999999999999994) is the value the sweep meant, the same for every pair
/// that the sweep spaces equally, so rows group by it.
pub fn tidy(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

/// Finds the parameters that vary among the variants (`coords` of each: label and value text)
/// and each variant's numeric value of them.
pub fn parameters(
    coords: &[Vec<(String, String)>],
) -> Result<(Vec<String>, Vec<Vec<f64>>), CompareError> {
    let mut labels: Vec<String> = Vec::new();
    for c in coords {
        for (l, _) in c {
            if !labels.contains(l) {
                labels.push(l.clone());
            }
        }
    }
    let value =
        |c: &Vec<(String, String)>, l: &str| c.iter().find(|(k, _)| k == l).map(|(_, v)| v.clone());
    let varying: Vec<String> = labels
        .into_iter()
        .filter(|l| {
            let first = value(&coords[0], l);
            coords.iter().any(|c| value(c, l) != first)
        })
        .collect();
    let mut values = Vec::with_capacity(coords.len());
    for c in coords {
        let mut row = Vec::with_capacity(varying.len());
        for l in &varying {
            let text = value(c, l).unwrap_or_default();
            let v: f64 = text
                .parse()
                .map_err(|_| CompareError::NotNumeric(l.clone(), text.clone()))?;
            row.push(v);
        }
        values.push(row);
    }
    Ok((varying, values))
}

/// The variant at the smallest value of every parameter, if one is.
pub fn finest(values: &[Vec<f64>]) -> Option<usize> {
    let n = values.first()?.len();
    let mins: Vec<f64> = (0..n)
        .map(|k| values.iter().map(|v| v[k]).fold(f64::INFINITY, f64::min))
        .collect();
    values
        .iter()
        .position(|v| v.iter().zip(&mins).all(|(a, b)| a == b))
}

/// Observed orders of every error column measured against the finest variant, along every
/// parameter: the rows whose other parameters equal the reference's, the reference left out
/// (its error is 0 by construction).
pub fn orders(
    parameters: &[String],
    columns: &[ErrorColumn],
    rows: &[Row],
    reference: usize,
) -> Vec<Order> {
    let mut out = Vec::new();
    for (k, p) in parameters.iter().enumerate() {
        for (c, col) in columns.iter().enumerate() {
            if !col.against_finest {
                continue;
            }
            let r = &rows[reference].values;
            let mut points: Vec<(f64, f64)> = rows
                .iter()
                .enumerate()
                .filter(|(i, row)| {
                    *i != reference
                        && row
                            .values
                            .iter()
                            .zip(r)
                            .enumerate()
                            .all(|(j, (a, b))| j == k || a == b)
                })
                .map(|(_, row)| (row.values[k], row.errors[c]))
                .collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            out.push(Order {
                parameter: p.clone(),
                error: col.name.clone(),
                order: observed_order(&points),
                points,
            });
        }
    }
    out
}

impl Comparison {
    /// `compare.csv`: `node, <parameters>, size, seconds, <errors>`; `seconds` (wall times the
    /// caller measured, one per row) is the only measured column, empty when unknown.
    pub fn table_csv(&self, seconds: &[Option<f64>]) -> String {
        let mut s = String::from("node");
        for p in &self.parameters {
            let _ = write!(s, ",{p}");
        }
        s.push_str(",size,seconds");
        for col in &self.columns {
            let _ = write!(s, ",{}", col.name);
        }
        s.push('\n');
        for (r, sec) in self.rows.iter().zip(seconds) {
            let _ = write!(s, "\"{}\"", r.node.replace('"', "\"\""));
            for v in &r.values {
                let _ = write!(s, ",{}", num(Some(*v)));
            }
            let _ = write!(s, ",{},{}", r.size, num(sec.map(round_ms)));
            for e in &r.errors {
                let _ = write!(s, ",{}", num(Some(*e)));
            }
            s.push('\n');
        }
        s
    }

    /// `orders.csv`: the observed order of each error along each parameter.
    pub fn orders_csv(&self) -> String {
        let mut s = String::from("parameter,error,order,points\n");
        for o in &self.orders {
            let _ = writeln!(
                s,
                "{},{},{},{}",
                o.parameter,
                o.error,
                num(o.order),
                o.points.len()
            );
        }
        s
    }
}

/// A number as CSV text: shortest round-trip form, empty when missing or not finite.
fn num(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x}"),
        _ => String::new(),
    }
}

/// Wall times to the millisecond: finer digits are noise.
fn round_ms(s: f64) -> f64 {
    (s * 1000.0).round() / 1000.0
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    fn c(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
        pairs
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    #[test]
    fn spacings_of_an_even_sweep_are_one_value() {
        // The paper's heights, 0.2 to 0.55 m in 15 steps, as the sweep writes them.
        let h: Vec<f64> = (0..15).map(|i| 0.2 + 0.025 * i as f64).collect();
        let raw: Vec<f64> = h.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(
            raw.iter().any(|&d| d != raw[0]),
            "the raw differences are not all equal bits: {raw:?}"
        );
        for d in raw {
            assert_eq!(tidy(d), 0.025);
        }
        assert_eq!(tidy(0.015625), 0.015625);
        assert_eq!(tidy(1e-300), 1e-300);
        assert!(tidy(f64::NAN).is_nan());
        assert_eq!(tidy(f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn parameters_are_the_varying_axes() {
        let coords = vec![
            c(&[("l0", "0.02"), ("scene", "wave"), ("cell", "1")]),
            c(&[("l0", "0.01"), ("scene", "wave"), ("cell", "1")]),
            c(&[("l0", "0.01"), ("scene", "wave"), ("cell", "0.5")]),
        ];
        let (p, v) = parameters(&coords).unwrap();
        assert_eq!(p, vec!["l0", "cell"]);
        assert_eq!(v, vec![vec![0.02, 1.0], vec![0.01, 1.0], vec![0.01, 0.5]]);
        assert_eq!(finest(&v), Some(2));
        // No variant finest in both: a diagonal sweep.
        assert_eq!(finest(&[vec![0.02, 0.5], vec![0.01, 1.0]]), None);
        let bad = vec![c(&[("method", "greedy")]), c(&[("method", "optimal")])];
        assert!(matches!(
            parameters(&bad),
            Err(CompareError::NotNumeric(l, v)) if l == "method" && v == "greedy"
        ));
    }

    #[test]
    fn orders_follow_each_parameter_at_the_reference() {
        let columns = vec![
            ErrorColumn {
                name: "e_m".into(),
                meaning: String::new(),
                against_finest: true,
            },
            ErrorColumn {
                name: "x_rel".into(),
                meaning: String::new(),
                against_finest: false,
            },
        ];
        // e = l0² + cell: along l0 at cell = 0.5 … the reference itself is left out.
        let mut rows = Vec::new();
        for &l0 in &[0.04, 0.02, 0.01] {
            for &cell in &[1.0, 0.5] {
                let e = if l0 == 0.01 && cell == 0.5 {
                    0.0
                } else {
                    l0 * l0 + (cell - 0.5)
                };
                rows.push(Row {
                    node: format!("{l0},{cell}"),
                    values: vec![l0, cell],
                    size: 0,
                    errors: vec![e, 1.0],
                });
            }
        }
        let reference = finest(&rows.iter().map(|r| r.values.clone()).collect::<Vec<_>>()).unwrap();
        assert_eq!(rows[reference].node, "0.01,0.5");
        let o = orders(&["l0".into(), "cell".into()], &columns, &rows, reference);
        assert_eq!(o.len(), 2);
        assert_eq!(o[0].parameter, "l0");
        assert_eq!(o[0].points, vec![(0.02, 0.02 * 0.02), (0.04, 0.04 * 0.04)]);
        assert!((o[0].order.unwrap() - 2.0).abs() < 1e-9);
        assert_eq!(o[1].parameter, "cell");
        assert_eq!(o[1].points, vec![(1.0, 0.01 * 0.01 + 0.5)]);
        assert_eq!(o[1].order, None);
    }

    #[test]
    fn the_table_lists_every_variant_with_its_time() {
        let c = two_rows();
        assert_eq!(
            c.table_csv(&[Some(1.23456), None]),
            "node,l0,size,seconds,front_rms_m\n\"a\",0.02,100,1.235,0.5\n\"b\",0.01,400,,0\n"
        );
        assert_eq!(c.orders_csv(), "parameter,error,order,points\n");
    }

    /// A comparison of two variants of one parameter, for tests here and in `plots`.
    pub(in crate::study) fn two_rows() -> Comparison {
        Comparison {
            metric: "front".into(),
            parameters: vec!["l0".into()],
            columns: vec![ErrorColumn {
                name: "front_rms_m".into(),
                meaning: String::new(),
                against_finest: true,
            }],
            reference: "b".into(),
            rows: vec![
                Row {
                    node: "a".into(),
                    values: vec![0.02],
                    size: 100,
                    errors: vec![0.5],
                },
                Row {
                    node: "b".into(),
                    values: vec![0.01],
                    size: 400,
                    errors: vec![0.0],
                },
            ],
            orders: vec![],
        }
    }
}

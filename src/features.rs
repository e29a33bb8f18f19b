//! The database of members and its features (docs/method.md §3): wave heights `h_n(a, t)`, maximum
//! heights `H_n(a)` (eq. 4) and the dissimilarity between members `D` (eq. 5).
//!
//! [`build_database`] turns the density fields (eq. 3) of all members, gridded on one shared
//! grid, into a [`Database`]; [`Database::section`] reads the heights at a cross-section plane
//! `x = s` for the editing step (eqs. 6–8).

pub mod dissimilarity;
pub mod tiles;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::field::height::column_heights;
use crate::field::{Fields, Grid2};

pub use dissimilarity::{Pairs, dissimilarity_raw, pair_sums, row_normalise};

/// The features of all members of a database, on their shared grid.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Database {
    /// Member ids in gather order (given by the caller); index `n` of every array below.
    pub members: Vec<String>,
    /// The grid all members share.
    pub grid: Grid2,
    /// Simulation time of each frame (seconds), taken from the first member.
    #[serde(with = "crate::codec::f64s")]
    pub times: Vec<f64>,
    /// Wave heights `h_n(a, t)` in metres: `N × T × nx` values (member, frame, column), see
    /// [`column_heights`] for how a column's height is found.
    #[serde(with = "crate::codec::f32s")]
    pub heights: Vec<f32>,
    /// Maximum heights `H_n(a) = max_t h_n(a, t)` (eq. 4) in metres: `N × nx`. With no frame,
    /// the grid bottom.
    #[serde(with = "crate::codec::f32s")]
    pub max_heights: Vec<f32>,
    /// Raw dissimilarity `D'_ij` (eq. 5) over all samples of all frames, `N × N` row-major:
    /// symmetric, zero diagonal.
    #[serde(with = "crate::codec::f64s")]
    pub dissimilarity_raw: Vec<f64>,
    /// Normalised dissimilarity `D_ij = D'_ij / max_j D'_ij` (eq. 5), `N × N` row-major: each
    /// row's maximum is 1, or the row is all 0 when its maximum `D'` is 0.
    #[serde(with = "crate::codec::f64s")]
    pub dissimilarity: Vec<f64>,
}

/// The heights of all members at one cross-section plane `x = s`.
#[derive(Clone, Debug, PartialEq)]
pub struct Section {
    /// `H_n(s) = max_t h_n(s, t)`, one per member (metres).
    pub max_heights: Vec<f64>,
    /// `h_n(s, t)`, `N` series of `T` heights (metres).
    pub series: Vec<Vec<f64>>,
}

/// Why a database cannot be built from the given members.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeaturesError {
    /// No member was given.
    #[error("the database has no member: give at least one member")]
    NoMembers,
    /// Two members have the same id.
    #[error("member id `{member}` appears twice: give every member a distinct id")]
    DuplicateMember {
        /// The repeated id.
        member: String,
    },
    /// A member is on another grid than the first member.
    #[error(
        "member `{member}` is on grid {found:?}, not on the grid {expected:?} of member `{first}`: grid all members with the same tank and grid parameters"
    )]
    GridMismatch {
        /// The offending member.
        member: String,
        /// The first member, whose grid is the reference.
        first: String,
        /// The reference grid.
        expected: Box<Grid2>,
        /// The offending member's grid.
        found: Box<Grid2>,
    },
    /// A member has another number of frames than the first member.
    #[error(
        "member `{member}` has {found} frames but member `{first}` has {expected}: give all members the same output frames"
    )]
    FrameMismatch {
        /// The offending member.
        member: String,
        /// The first member, whose frame count is the reference.
        first: String,
        /// The reference frame count.
        expected: usize,
        /// The offending member's frame count.
        found: usize,
    },
    /// A member's data does not hold one grid's worth of samples per frame.
    #[error(
        "member `{member}` holds {found} samples but its {frames} frames need {expected}: regrid the member"
    )]
    DataLength {
        /// The offending member.
        member: String,
        /// Its frame count.
        frames: usize,
        /// Samples needed.
        expected: usize,
        /// Samples held.
        found: usize,
    },
    /// A member's fields could not be had, or the caller refused them.
    #[error("member `{member}`: {why}")]
    Member {
        /// The member.
        member: String,
        /// Why.
        why: String,
    },
    /// A tile of a database cut into blocks ([`tiles`]) is wrong or missing.
    #[error("tile {tile}: {why}")]
    Tile {
        /// The tile's index.
        tile: usize,
        /// What is wrong.
        why: String,
    },
    /// The iso level is not a finite number.
    #[error("iso level {iso} is not a finite number: use the grid's iso level, e.g. 0.5")]
    BadIso {
        /// The given level.
        iso: f64,
    },
}

/// Checks that member `id` is on `grid` with `frames` frames, the first member's (whose id
/// is `first`), and that its data has the right length.
fn check_member(
    id: &str,
    f: &Fields,
    first: &str,
    (grid, frames): (Grid2, usize),
) -> Result<(), FeaturesError> {
    if f.grid != grid {
        return Err(FeaturesError::GridMismatch {
            member: id.to_string(),
            first: first.to_string(),
            expected: Box::new(grid),
            found: Box::new(f.grid),
        });
    }
    if f.frames() != frames {
        return Err(FeaturesError::FrameMismatch {
            member: id.to_string(),
            first: first.to_string(),
            expected: frames,
            found: f.frames(),
        });
    }
    let expected = f.frames().saturating_mul(f.grid.len());
    if f.data.len() != expected {
        return Err(FeaturesError::DataLength {
            member: id.to_string(),
            frames: f.frames(),
            expected,
            found: f.data.len(),
        });
    }
    Ok(())
}

/// Builds the database features of `members` (id and density fields, in gather order): the
/// heights of every member, frame and column at iso level `iso`, their maxima (eq. 4), and the
/// raw and row-normalised dissimilarities (eq. 5, see [`dissimilarity`] for the exact blocked
/// sum). All members must share the grid and the frame count; the error names the first
/// member that does not. Parallel over members × frames and over sample chunks; bit-identical
/// for any thread count.
pub fn build_database(members: &[(String, &Fields)], iso: f64) -> Result<Database, FeaturesError> {
    let ids: Vec<String> = members.iter().map(|(id, _)| id.clone()).collect();
    build_database_streamed(&ids, iso, usize::MAX, |k| Ok(members[k].1))
}

/// The members of one build, handed over by the caller's `load` (member index to fields):
/// ids checked to be distinct, the first member loaded and checked, and every later one
/// checked against it as it is loaded.
struct Members<'a, L> {
    ids: &'a [String],
    load: L,
    grid: Grid2,
    frames: usize,
}

impl<'a, M, L> Members<'a, L>
where
    M: std::ops::Deref<Target = Fields> + Send + Sync,
    L: Fn(usize) -> Result<M, String> + Sync,
{
    /// Checks `iso` and the ids, and loads the first member, which it returns.
    fn open(ids: &'a [String], iso: f64, load: L) -> Result<(Members<'a, L>, M), FeaturesError> {
        if !iso.is_finite() {
            return Err(FeaturesError::BadIso { iso });
        }
        let Some(first_id) = ids.first() else {
            return Err(FeaturesError::NoMembers);
        };
        let mut seen = std::collections::HashSet::new();
        for id in ids {
            if !seen.insert(id.as_str()) {
                return Err(FeaturesError::DuplicateMember { member: id.clone() });
            }
        }
        let first = load(0).map_err(|why| FeaturesError::Member {
            member: first_id.clone(),
            why,
        })?;
        let (grid, frames) = (first.grid, first.frames());
        check_member(first_id, &first, first_id, (grid, frames))?;
        Ok((
            Members {
                ids,
                load,
                grid,
                frames,
            },
            first,
        ))
    }

    /// Loads members `lo..hi` in parallel, each checked against the first; `have` is member
    /// `lo`, already loaded. The error is the first member's in gather order.
    fn block(&self, (lo, hi): (usize, usize), have: Option<M>) -> Result<Vec<M>, FeaturesError> {
        let rest = lo + usize::from(have.is_some());
        let loaded: Vec<Result<M, FeaturesError>> = (rest..hi)
            .into_par_iter()
            .map(|k| {
                let m = (self.load)(k).map_err(|why| FeaturesError::Member {
                    member: self.ids[k].clone(),
                    why,
                })?;
                check_member(&self.ids[k], &m, &self.ids[0], (self.grid, self.frames))?;
                Ok(m)
            })
            .collect();
        have.into_iter().map(Ok).chain(loaded).collect()
    }

    /// The heights `h_n(a, t)` (`heights`, member × frame × column) and their maxima over
    /// frames, `H_n(a)` of eq. 4 (`max_heights`, member × column), of the loaded `members`.
    fn heights(&self, members: &[M], iso: f64, heights: &mut [f32], max_heights: &mut [f32]) {
        let (grid, frames, nx) = (&self.grid, self.frames, self.grid.nx);
        if nx == 0 {
            return;
        }
        heights.par_chunks_mut(nx).enumerate().for_each(|(k, out)| {
            let (m, t) = (k / frames, k % frames);
            out.copy_from_slice(&column_heights(grid, members[m].frame(t), iso));
        });
        max_heights.fill(grid.origin[1] as f32);
        for (m, out) in max_heights.chunks_mut(nx).enumerate() {
            for t in 0..frames {
                let row = &heights[(m * frames + t) * nx..(m * frames + t + 1) * nx];
                for (o, &h) in out.iter_mut().zip(row) {
                    // The first frame replaces the placeholder so that H = max over frames only.
                    *o = if t == 0 { h } else { o.max(h) };
                }
            }
        }
    }
}

/// Bytes of members' fields in one block of [`build_database_streamed`]: it holds at most
/// two blocks at once, so a database of any size is built in about twice this.
pub const BLOCK_BYTES: usize = 384 << 20;

/// [`build_database`] for members handed over by `load` (member index to its fields) a block
/// at a time: blocks of about `block_bytes` of fields, at most two held at once. Every pair
/// of blocks is visited once, a block against itself and against each later block; a block
/// is loaded once as the row and again as a column for each earlier block, except the block
/// after the row, which stays to be the next row (`1 + b(b − 1)/2` block loads for `b`
/// blocks). The result is bit-identical to [`build_database`] for any block size, since a
/// pair's sum depends only on its two members (test `blocks_give_the_same_database`).
pub fn build_database_streamed<M, L>(
    ids: &[String],
    iso: f64,
    block_bytes: usize,
    load: L,
) -> Result<Database, FeaturesError>
where
    M: std::ops::Deref<Target = Fields> + Send + Sync,
    L: Fn(usize) -> Result<M, String> + Sync,
{
    let (members, first) = Members::open(ids, iso, load)?;
    let times = first.times.clone();
    let (grid, frames, n) = (members.grid, members.frames, ids.len());
    let nx = grid.nx;
    let per_member = first.data.len().saturating_mul(4).max(1);
    let block = (block_bytes / per_member).clamp(1, n);
    let blocks: Vec<(usize, usize)> = (0..n.div_ceil(block))
        .map(|b| (b * block, ((b + 1) * block).min(n)))
        .collect();

    let mut heights = vec![0.0f32; n * frames * nx];
    let mut max_heights = vec![0.0f32; n * nx];
    let mut raw = vec![0.0f64; n * n];
    let set = |raw: &mut [f64], i: usize, j: usize, v: f64| {
        raw[i * n + j] = v;
        raw[j * n + i] = v;
    };
    let mut row = members.block(blocks[0], Some(first))?;
    for (a, &(lo, hi)) in blocks.iter().enumerate() {
        members.heights(
            &row,
            iso,
            &mut heights[lo * frames * nx..hi * frames * nx],
            &mut max_heights[lo * nx..hi * nx],
        );
        let data: Vec<&[f32]> = row.iter().map(|f| f.data.as_slice()).collect();
        let within = pair_sums(&data, Pairs::Within);
        let mut k = 0;
        for i in lo..hi {
            for j in i + 1..hi {
                set(&mut raw, i, j, within[k]);
                k += 1;
            }
        }
        drop(data);
        let mut next = None;
        // Later blocks last to first, so the one after the row is loaded last and stays.
        for &(clo, chi) in blocks[a + 1..].iter().rev() {
            let col = members.block((clo, chi), None)?;
            let both: Vec<&[f32]> = row.iter().chain(&col).map(|f| f.data.as_slice()).collect();
            let across = pair_sums(&both, Pairs::Across(hi - lo));
            for i in lo..hi {
                for j in clo..chi {
                    set(&mut raw, i, j, across[(i - lo) * (chi - clo) + (j - clo)]);
                }
            }
            drop(both);
            if clo == hi {
                next = Some(col);
            }
        }
        match next {
            Some(col) => row = col,
            None => break,
        }
    }

    let normalised = row_normalise(&raw, n);
    Ok(Database {
        members: ids.to_vec(),
        grid,
        times,
        heights,
        max_heights,
        dissimilarity_raw: raw,
        dissimilarity: normalised,
    })
}

impl Database {
    /// Number of members `N`.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// True when the database holds no member.
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// Number of frames `T`.
    pub fn frames(&self) -> usize {
        self.times.len()
    }

    /// Index of the member with id `id`.
    pub fn member_index(&self, id: &str) -> Option<usize> {
        self.members.iter().position(|m| m == id)
    }

    /// `h_n(a, t)` of member `n`, frame `t`, all columns.
    pub fn heights_at(&self, n: usize, t: usize) -> &[f32] {
        let nx = self.grid.nx;
        let k = n * self.frames() + t;
        &self.heights[k * nx..(k + 1) * nx]
    }

    /// The heights at the cross-section plane `x = s` (metres): `h_n(s, t)` by linear
    /// interpolation between the two neighbouring columns, and `H_n(s) = max_t h_n(s, t)`, so
    /// eq. 4 holds at `s` too (between columns this can be lower than interpolating `H_n(a)`;
    /// on a column it is the same). With no frame, `H_n(s)` is the grid bottom. `None` when
    /// `s` is outside `[x(0), x(nx - 1)]` (a rounding tolerance of 1e-9 cells is allowed) or
    /// not finite.
    pub fn section(&self, s: f64) -> Option<Section> {
        let g = &self.grid;
        if g.nx == 0 || !s.is_finite() || g.cell.is_nan() || g.cell <= 0.0 {
            return None;
        }
        let last = (g.nx - 1) as f64;
        let a = (s - g.origin[0]) / g.cell;
        if !(a >= -1e-9 && a <= last + 1e-9) {
            return None;
        }
        let a = a.clamp(0.0, last);
        let i0 = (a.floor() as usize).min(g.nx.saturating_sub(2));
        let w = a - i0 as f64;
        let i1 = (i0 + 1).min(g.nx - 1);
        let (n, frames) = (self.len(), self.frames());
        let series: Vec<Vec<f64>> = (0..n)
            .map(|m| {
                (0..frames)
                    .map(|t| {
                        let h = self.heights_at(m, t);
                        (1.0 - w) * h[i0] as f64 + w * h[i1] as f64
                    })
                    .collect()
            })
            .collect();
        let max_heights = series
            .iter()
            .map(|s| s.iter().copied().reduce(f64::max).unwrap_or(g.origin[1]))
            .collect();
        Some(Section {
            max_heights,
            series,
        })
    }
}

/// An f32 as the f64 with the same shortest decimal form, so JSON shows `0.3`, not
/// `0.30000001192092896`.
fn short(v: f32) -> f64 {
    format!("{v}").parse().unwrap_or(f64::NAN)
}

/// The database as JSON for viewers and reports:
/// `{"members": [{"id": ..., "name": ...}], "x": [column x], "H": [[H_n(a)]] (N × columns),
/// "D": [[D_ij]] (N × N), "frames": T}`. Non-finite numbers become `null`.
pub fn to_json(db: &Database) -> serde_json::Value {
    let nx = db.grid.nx;
    let n = db.len();
    let members: Vec<serde_json::Value> = db
        .members
        .iter()
        .map(|id| serde_json::json!({ "id": id, "name": member_label(id) }))
        .collect();
    let x: Vec<f64> = (0..nx).map(|i| db.grid.x(i)).collect();
    let h: Vec<Vec<f64>> = (0..n)
        .map(|m| {
            db.max_heights[m * nx..(m + 1) * nx]
                .iter()
                .map(|&v| short(v))
                .collect()
        })
        .collect();
    let d: Vec<Vec<f64>> = (0..n)
        .map(|i| db.dissimilarity[i * n..(i + 1) * n].to_vec())
        .collect();
    serde_json::json!({
        "members": members,
        "x": x,
        "H": h,
        "D": d,
        "frames": db.frames(),
    })
}

/// Quotes a CSV field when it holds a separator, quote or line break (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// How outputs name a member to their readers: the sweep values of its node id
/// (`grid[column_height=0.3]` → `column_height=0.3`), as `selection.csv` and `max_heights.csv`
/// both do, so the two join on it. An id without values is its own name.
pub fn member_label(id: &str) -> &str {
    crate::node::id_values(id).unwrap_or(id)
}

/// The maximum heights `H_n(a)` as CSV: a header `x,<id 1>,<id 2>,...`, then one line per
/// column with its x and each member's `H_n(a)` (metres, shortest round-trip decimals).
pub fn heights_csv(db: &Database) -> String {
    let nx = db.grid.nx;
    let mut out = String::from("x");
    for id in &db.members {
        out.push(',');
        out.push_str(&csv_field(member_label(id)));
    }
    out.push('\n');
    for i in 0..nx {
        out.push_str(&format!("{}", db.grid.x(i)));
        for m in 0..db.len() {
            out.push_str(&format!(",{}", db.max_heights[m * nx + i]));
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::grid::testing::block;
    use crate::field::grid::{GridParams, density_frames, tank_grid};

    const L0: f64 = 0.01;

    /// Members: lattice blocks of `rows` rows (and a column shift per frame), 3 frames.
    pub(crate) fn member(rows: &[usize], grid: &Grid2) -> Fields {
        let p = GridParams::default();
        let blocks: Vec<_> = rows
            .iter()
            .enumerate()
            .map(|(t, &r)| block(0.0, 0.0, 20 + 5 * t, r, L0))
            .collect();
        let frames: Vec<(f64, &[f32], &[f32])> = blocks
            .iter()
            .enumerate()
            .map(|(t, (x, y))| (t as f64 * 0.1, x.as_slice(), y.as_slice()))
            .collect();
        density_frames(grid, &frames, L0, &p)
    }

    pub(crate) fn grid() -> Grid2 {
        tank_grid([0.5, 0.3], L0, &GridParams::default())
    }

    /// Heights, their maxima (eq. 4) and the D invariants on lattice blocks.
    #[test]
    fn blocks_give_heights_maxima_and_dissimilarity() {
        let g = grid();
        let a = member(&[10, 8, 6], &g);
        let b = member(&[12, 12, 4], &g);
        let c = a.clone();
        let ms = vec![("a".to_string(), &a), ("b".into(), &b), ("c".into(), &c)];
        let db = build_database(&ms, 0.5).unwrap();
        assert_eq!((db.len(), db.frames()), (3, 3));
        assert_eq!(db.heights.len(), 3 * 3 * g.nx);
        // Column at x = 0.1 (inside every block, between particle columns): h ≈ rows·l0 (top
        // row + l0/2), within 0.15 l0 (see the height tests for the measured deviations).
        let i = 10;
        for (m, rows) in [(0, [10, 8, 6]), (1, [12, 12, 4])] {
            for t in 0..3 {
                let h = db.heights_at(m, t)[i] as f64;
                assert!((h - rows[t] as f64 * L0).abs() < 0.15 * L0, "{m} {t} {h}");
            }
            let hmax = db.max_heights[m * g.nx + i];
            let expect = (0..3)
                .map(|t| db.heights_at(m, t)[i])
                .fold(f32::MIN, f32::max);
            assert_eq!(hmax, expect);
        }
        let n = 3;
        let (raw, d) = (&db.dissimilarity_raw, &db.dissimilarity);
        assert_eq!(raw[2], 0.0, "a and c are identical");
        for r in 0..n {
            assert_eq!(d[r * n + r], 0.0);
            for s in 0..n {
                assert_eq!(raw[r * n + s], raw[s * n + r]);
            }
            assert_eq!(
                d[r * n..(r + 1) * n].iter().copied().fold(0.0, f64::max),
                1.0
            );
        }
        assert_eq!(d[1], 1.0);
    }

    #[test]
    fn sections_interpolate_between_columns() {
        let g = grid();
        let a = member(&[10, 8, 6], &g);
        let db = build_database(&[("a".to_string(), &a)], 0.5).unwrap();
        assert_eq!(db.dissimilarity, vec![0.0]);
        // On a column: the stored values.
        let s = db.section(g.x(7)).unwrap();
        for t in 0..3 {
            assert_eq!(s.series[0][t], db.heights_at(0, t)[7] as f64);
        }
        assert_eq!(s.max_heights[0], db.max_heights[7] as f64);
        // At the block's right edge of frame 0 (x = 0.2) the height falls between columns:
        // a quarter of the way from column 21 to 22 interpolates linearly.
        let x = g.x(21) + 0.25 * g.cell;
        let s = db.section(x).unwrap();
        let (h0, h1) = (
            db.heights_at(0, 0)[21] as f64,
            db.heights_at(0, 0)[22] as f64,
        );
        assert!((s.series[0][0] - (0.75 * h0 + 0.25 * h1)).abs() < 1e-12);
        assert_eq!(
            s.max_heights[0],
            s.series[0].iter().copied().fold(f64::MIN, f64::max)
        );
        // The ends are inside, beyond them is not.
        assert!(db.section(0.0).is_some());
        assert!(db.section(g.x(g.nx - 1)).is_some());
        assert!(db.section(-1e-6).is_none());
        assert!(db.section(g.x(g.nx - 1) + 1e-6).is_none());
        assert!(db.section(f64::NAN).is_none());
    }

    #[test]
    fn mismatched_members_are_named() {
        let g = grid();
        let a = member(&[10, 8, 6], &g);
        let short = member(&[10, 8], &g);
        let other = Fields {
            grid: Grid2 { nx: g.nx - 1, ..g },
            ..a.clone()
        };
        let bad_len = Fields {
            data: a.data[1..].to_vec(),
            ..a.clone()
        };
        let err = |ms: &[(String, &Fields)]| build_database(ms, 0.5).unwrap_err();
        let e = err(&[("a".into(), &a), ("s".into(), &short)]);
        assert!(matches!(&e, FeaturesError::FrameMismatch { member, .. } if member == "s"));
        assert!(e.to_string().contains("member `s` has 2 frames"), "{e}");
        let e = err(&[("a".into(), &a), ("o".into(), &other)]);
        assert!(matches!(&e, FeaturesError::GridMismatch { member, .. } if member == "o"));
        let e = err(&[("a".into(), &a), ("l".into(), &bad_len)]);
        assert!(matches!(&e, FeaturesError::DataLength { member, .. } if member == "l"));
        let e = err(&[("a".into(), &a), ("a".into(), &a)]);
        assert!(matches!(&e, FeaturesError::DuplicateMember { .. }));
        assert_eq!(err(&[]), FeaturesError::NoMembers);
        assert!(matches!(
            build_database(&[("a".into(), &a)], f64::NAN),
            Err(FeaturesError::BadIso { .. })
        ));
    }

    #[test]
    fn json_csv_and_msgpack_forms() {
        let g = grid();
        let a = member(&[10, 8, 6], &g);
        let b = member(&[12, 12, 4], &g);
        let db = build_database(&[("a".into(), &a), ("b,\"x\"".into(), &b)], 0.5).unwrap();
        let j = to_json(&db);
        assert_eq!(j["members"][1]["id"], "b,\"x\"");
        assert_eq!(j["x"].as_array().unwrap().len(), g.nx);
        assert_eq!(j["H"].as_array().unwrap().len(), 2);
        assert_eq!(j["H"][0].as_array().unwrap().len(), g.nx);
        assert_eq!(j["D"][0][1], 1.0);
        assert_eq!(j["frames"], 3);
        assert_eq!(
            j["H"][1][3].as_f64().unwrap(),
            short(db.max_heights[g.nx + 3])
        );
        let csv = heights_csv(&db);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "x,a,\"b,\"\"x\"\"\"");
        assert_eq!(lines.len(), 1 + g.nx);
        let row: Vec<f32> = lines[4].split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!(
            row,
            vec![g.x(3) as f32, db.max_heights[3], db.max_heights[g.nx + 3]]
        );
        let bytes = rmp_serde::to_vec(&db).unwrap();
        let back: Database = rmp_serde::from_slice(&bytes).unwrap();
        assert_eq!(back, db);
    }

    #[test]
    fn build_is_bit_identical_across_thread_counts() {
        let g = grid();
        let ms: Vec<Fields> = (0..4)
            .map(|k| member(&[8 + k, 10 - k, 5 + 2 * k], &g))
            .collect();
        let named: Vec<(String, &Fields)> = ms
            .iter()
            .enumerate()
            .map(|(k, f)| (format!("m{k}"), f))
            .collect();
        let run =
            |threads| crate::testing::on_threads(threads, || build_database(&named, 0.5).unwrap());
        let (one, two) = (run(1), run(2));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&one.dissimilarity_raw), bits(&two.dissimilarity_raw));
        assert_eq!(one, two);
    }

    /// Blocks of one, two, three and all members give the database built from all at once,
    /// bit for bit, loading each member as often as the schedule says and no more than two
    /// blocks at a time.
    #[test]
    fn blocks_give_the_same_database() {
        let g = grid();
        let ms: Vec<Fields> = (0..7)
            .map(|k| member(&[8 + k, 12 - k, 5 + (k * 3) % 7], &g))
            .collect();
        let ids: Vec<String> = (0..7).map(|k| format!("m{k}")).collect();
        let named: Vec<(String, &Fields)> = ids.iter().cloned().zip(&ms).collect();
        let whole = build_database(&named, 0.5).unwrap();
        assert!(whole.dissimilarity_raw.iter().filter(|&&v| v > 0.0).count() == 42);
        let bytes = ms[0].data.len() * 4;
        for per_block in [1, 2, 3, 7] {
            let count = std::sync::atomic::AtomicUsize::new(0);
            let db = build_database_streamed(&ids, 0.5, per_block * bytes, |k| {
                count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                Ok(&ms[k])
            })
            .unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&db.dissimilarity_raw), bits(&whole.dissimilarity_raw));
            assert_eq!(db, whole, "blocks of {per_block}");
            // The first block once, then every later block once for each earlier row (the
            // row's successor stays loaded).
            let sizes: Vec<usize> = (0..7)
                .step_by(per_block)
                .map(|lo| per_block.min(7 - lo))
                .collect();
            let expect = sizes[0]
                + (0..sizes.len())
                    .map(|a| sizes[a + 1..].iter().sum::<usize>())
                    .sum::<usize>();
            assert_eq!(count.into_inner(), expect, "blocks of {per_block}");
        }
    }

    /// A member that cannot be read, or one on another grid, is named whatever block it is in;
    /// an error stops the build.
    #[test]
    fn a_bad_member_in_a_later_block_is_named() {
        let g = grid();
        let a = member(&[10, 8, 6], &g);
        let other = Fields {
            grid: Grid2 { nx: g.nx - 1, ..g },
            ..a.clone()
        };
        let ids: Vec<String> = (0..5).map(|k| format!("m{k}")).collect();
        let bytes = a.data.len() * 4;
        let e = build_database_streamed(&ids, 0.5, 2 * bytes, |k| {
            if k == 3 {
                Err("blob damaged".to_string())
            } else {
                Ok(&a)
            }
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "member `m3`: blob damaged");
        let e = build_database_streamed(&ids, 0.5, 2 * bytes, |k| {
            Ok(if k == 4 { &other } else { &a })
        })
        .unwrap_err();
        assert!(
            matches!(&e, FeaturesError::GridMismatch { member, first, .. } if member == "m4" && first == "m0")
        );
    }
}

//! The database's features computed in tiles, for a cluster: the members are cut into blocks,
//! and each tile, one pair of blocks, is computed on its own (a node of the `dissimilarity`
//! kind) and then [`assemble`]d into the [`Database`] that [`super::build_database`] gives,
//! bit for bit.
//!
//! A tile of blocks `a <= b` holds eq. 5's sums `D'_ij` for `i` in block `a` and `j` in block
//! `b` (the pairs `i < j` when `a = b`); a diagonal tile also holds its block's heights and
//! their maxima (eq. 4). A pair's sum depends only on its two members (see
//! [`super::dissimilarity`]), so any cut gives the same bits.

use serde::{Deserialize, Serialize};

use super::{Database, FeaturesError, Members, Pairs, pair_sums, row_normalise};
use crate::field::{Fields, Grid2};

/// Most blocks a database may be cut into (2080 tiles).
pub const MAX_BLOCKS: usize = 64;

/// The number of tiles of `blocks` blocks: every pair `a <= b`.
pub fn tile_count(blocks: usize) -> usize {
    blocks * (blocks + 1) / 2
}

/// The blocks `(a, b)`, `a <= b`, of tile `tile`: tiles go row by row, `(0, 0), (0, 1), …,
/// (0, B − 1), (1, 1), …`. `None` past the last tile.
pub fn tile_blocks(blocks: usize, tile: usize) -> Option<(usize, usize)> {
    let mut first = 0;
    for a in 0..blocks {
        let row = blocks - a;
        if tile < first + row {
            return Some((a, a + tile - first));
        }
        first += row;
    }
    None
}

/// The members of block `b` of `n` members cut into `blocks` blocks: as even as can be, the
/// larger blocks last.
pub fn block_range(n: usize, blocks: usize, b: usize) -> (usize, usize) {
    (b * n / blocks, (b + 1) * n / blocks)
}

/// One tile of a database's features.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct PairTile {
    /// Every member id of the database, in gather order (the same in every tile).
    pub members: Vec<String>,
    /// The grid all members share.
    pub grid: Grid2,
    /// Simulation time of each frame (seconds), taken from the first member.
    #[serde(with = "crate::codec::f64s")]
    pub times: Vec<f64>,
    /// The blocks the members are cut into.
    pub blocks: usize,
    /// This tile's index (see [`tile_blocks`]).
    pub tile: usize,
    /// On a diagonal tile, `h_n(a, t)` of its block's members (member × frame × column, as in
    /// [`Database::heights`]); empty otherwise.
    #[serde(with = "crate::codec::f32s")]
    pub heights: Vec<f32>,
    /// On a diagonal tile, `H_n(a)` of its block's members (eq. 4); empty otherwise.
    #[serde(with = "crate::codec::f32s")]
    pub max_heights: Vec<f32>,
    /// `D'_ij` (eq. 5): the pairs `i < j` of the block packed row by row on a diagonal tile,
    /// else row-major over (block `a`) × (block `b`).
    #[serde(with = "crate::codec::f64s")]
    pub sums: Vec<f64>,
}

/// Computes tile `tile` of the database of `ids` (members handed over by `load`, as for
/// [`super::build_database_streamed`]) cut into `blocks` blocks. The first member is always
/// loaded too, as the reference every member is checked against, so a tile refuses what the
/// whole build would, with the same message.
pub fn compute_tile<M, L>(
    ids: &[String],
    iso: f64,
    blocks: usize,
    tile: usize,
    load: L,
) -> Result<PairTile, FeaturesError>
where
    M: std::ops::Deref<Target = Fields> + Send + Sync,
    L: Fn(usize) -> Result<M, String> + Sync,
{
    let n = ids.len();
    let bad = |why: String| FeaturesError::Tile { tile, why };
    if blocks == 0 || blocks > n.max(1) {
        return Err(bad(format!(
            "{blocks} blocks of {n} members: give between 1 and {} blocks",
            n.max(1)
        )));
    }
    let (a, b) = tile_blocks(blocks, tile).ok_or_else(|| {
        bad(format!(
            "{blocks} blocks make {} tiles, numbered from 0",
            tile_count(blocks)
        ))
    })?;
    let (members, first) = Members::open(ids, iso, load)?;
    let times = first.times.clone();
    let (ra, rb) = (block_range(n, blocks, a), block_range(n, blocks, b));
    let row = members.block(ra, (ra.0 == 0).then_some(first))?;
    let mut tile_out = PairTile {
        members: ids.to_vec(),
        grid: members.grid,
        times,
        blocks,
        tile,
        heights: Vec::new(),
        max_heights: Vec::new(),
        sums: Vec::new(),
    };
    if a == b {
        let (count, nx) = (ra.1 - ra.0, members.grid.nx);
        tile_out.heights = vec![0.0; count * members.frames * nx];
        tile_out.max_heights = vec![0.0; count * nx];
        members.heights(&row, iso, &mut tile_out.heights, &mut tile_out.max_heights);
        let data: Vec<&[f32]> = row.iter().map(|f| f.data.as_slice()).collect();
        tile_out.sums = pair_sums(&data, Pairs::Within);
    } else {
        let col = members.block(rb, None)?;
        let both: Vec<&[f32]> = row.iter().chain(&col).map(|f| f.data.as_slice()).collect();
        tile_out.sums = pair_sums(&both, Pairs::Across(ra.1 - ra.0));
    }
    Ok(tile_out)
}

/// The database from its tiles, in any order: bit-identical to [`super::build_database`] of
/// the same members. Refuses tiles of different databases or cuts, a tile given twice, a
/// missing tile, and a tile whose arrays do not fit its blocks.
pub fn assemble<T>(tiles: impl IntoIterator<Item = T>) -> Result<Database, FeaturesError>
where
    T: std::ops::Deref<Target = PairTile>,
{
    let mut db: Option<Database> = None;
    let mut blocks = 0;
    let mut seen: Vec<bool> = Vec::new();
    for t in tiles {
        let bad = |why: String| FeaturesError::Tile { tile: t.tile, why };
        let db = match &mut db {
            Some(db) => {
                if t.members != db.members || t.blocks != blocks {
                    return Err(bad(format!(
                        "it is a tile of another database ({} members in {} blocks, not {} in \
                         {blocks}): give one database's tiles",
                        t.members.len(),
                        t.blocks,
                        db.members.len()
                    )));
                }
                if t.grid != db.grid || t.times != db.times {
                    return Err(bad(
                        "its members are on another grid or frame times than the first tile's: \
                         recompute the tiles from one database"
                            .into(),
                    ));
                }
                db
            }
            None => {
                let n = t.members.len();
                if t.blocks == 0 || t.blocks > n.max(1) {
                    return Err(bad(format!("{} blocks of {n} members", t.blocks)));
                }
                blocks = t.blocks;
                seen = vec![false; tile_count(blocks)];
                let nx = t.grid.nx;
                db.insert(Database {
                    members: t.members.clone(),
                    grid: t.grid,
                    times: t.times.clone(),
                    heights: vec![0.0; n * t.times.len() * nx],
                    max_heights: vec![0.0; n * nx],
                    dissimilarity_raw: vec![0.0; n * n],
                    dissimilarity: Vec::new(),
                })
            }
        };
        let Some((a, b)) = tile_blocks(blocks, t.tile) else {
            return Err(bad(format!(
                "{blocks} blocks make only {} tiles",
                tile_count(blocks)
            )));
        };
        if std::mem::replace(&mut seen[t.tile], true) {
            return Err(bad("it is given twice".into()));
        }
        let n = db.members.len();
        let (frames, nx) = (db.times.len(), db.grid.nx);
        let ((alo, ahi), (blo, bhi)) = (block_range(n, blocks, a), block_range(n, blocks, b));
        let (na, nb) = (ahi - alo, bhi - blo);
        let (pairs, rows) = match a == b {
            true => (na * na.saturating_sub(1) / 2, na),
            false => (na * nb, 0),
        };
        if t.sums.len() != pairs
            || t.heights.len() != rows * frames * nx
            || t.max_heights.len() != rows * nx
        {
            return Err(bad(format!(
                "it holds {} sums, {} heights and {} maxima where blocks {a} and {b} need \
                 {pairs}, {} and {}: recompute it",
                t.sums.len(),
                t.heights.len(),
                t.max_heights.len(),
                rows * frames * nx,
                rows * nx
            )));
        }
        let raw = &mut db.dissimilarity_raw;
        let mut set = |i: usize, j: usize, v: f64| {
            raw[i * n + j] = v;
            raw[j * n + i] = v;
        };
        let mut k = 0;
        for i in alo..ahi {
            let from = if a == b { i + 1 } else { blo };
            for j in from..bhi {
                set(i, j, t.sums[k]);
                k += 1;
            }
        }
        if a == b {
            db.heights[alo * frames * nx..ahi * frames * nx].copy_from_slice(&t.heights);
            db.max_heights[alo * nx..ahi * nx].copy_from_slice(&t.max_heights);
        }
    }
    let Some(mut db) = db else {
        return Err(FeaturesError::NoMembers);
    };
    if let Some(missing) = seen.iter().position(|&s| !s) {
        return Err(FeaturesError::Tile {
            tile: missing,
            why: format!(
                "it is missing: {blocks} blocks need all {} tiles",
                tile_count(blocks)
            ),
        });
    }
    db.dissimilarity = row_normalise(&db.dissimilarity_raw, db.members.len());
    Ok(db)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::build_database;
    use crate::features::tests::{grid, member};

    #[test]
    fn tiles_are_numbered_row_by_row_and_blocks_cover_the_members() {
        let all: Vec<(usize, usize)> = (0..tile_count(3))
            .map(|t| tile_blocks(3, t).unwrap())
            .collect();
        assert_eq!(all, [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]);
        assert_eq!(tile_blocks(3, 6), None);
        assert_eq!(tile_blocks(1, 0), Some((0, 0)));
        for (n, blocks) in [(7, 3), (7, 7), (5, 1), (1000, 64)] {
            let ranges: Vec<_> = (0..blocks).map(|b| block_range(n, blocks, b)).collect();
            assert_eq!(ranges[0].0, 0);
            assert_eq!(ranges[blocks - 1].1, n);
            for w in ranges.windows(2) {
                assert_eq!(w[0].1, w[1].0);
            }
            let sizes: Vec<usize> = ranges.iter().map(|r| r.1 - r.0).collect();
            assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1);
        }
    }

    /// Every cut of 7 members, assembled from its tiles in reverse order, is the database
    /// built at once, bit for bit; and eq. 5 holds against a direct f64 sum to 1e-12.
    #[test]
    fn tiles_assemble_into_the_whole_database() {
        let g = grid();
        let ms: Vec<Fields> = (0..7)
            .map(|k| member(&[8 + k, 12 - k, 5 + (k * 3) % 7], &g))
            .collect();
        let ids: Vec<String> = (0..7).map(|k| format!("m{k}")).collect();
        let named: Vec<(String, &Fields)> = ids.iter().cloned().zip(&ms).collect();
        let whole = build_database(&named, 0.5).unwrap();
        for blocks in 1..=7 {
            let tiles: Vec<PairTile> = (0..tile_count(blocks))
                .rev()
                .map(|t| compute_tile(&ids, 0.5, blocks, t, |k| Ok(&ms[k])).unwrap())
                .collect();
            let db = assemble(tiles.iter()).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&db.dissimilarity_raw), bits(&whole.dissimilarity_raw));
            assert_eq!(db, whole, "{blocks} blocks");
        }
        for i in 0..7 {
            for j in 0..7 {
                let direct: f64 = ms[i]
                    .data
                    .iter()
                    .zip(&ms[j].data)
                    .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
                    .sum();
                let got = whole.dissimilarity_raw[i * 7 + j];
                assert!(
                    (got - direct).abs() <= 1e-12 * direct.max(f64::MIN_POSITIVE),
                    "{i} {j}: {got} against {direct}"
                );
            }
        }
    }

    #[test]
    fn a_tile_loads_only_its_blocks_and_the_first_member() {
        let g = grid();
        let ms: Vec<Fields> = (0..6).map(|k| member(&[8 + k, 9, 7], &g)).collect();
        let ids: Vec<String> = (0..6).map(|k| format!("m{k}")).collect();
        for (tile, want) in [
            (0, vec![0, 1]),
            (1, vec![0, 1, 2, 3]),
            (4, vec![0, 2, 3, 4, 5]),
        ] {
            let loaded = std::sync::Mutex::new(Vec::new());
            compute_tile(&ids, 0.5, 3, tile, |k| {
                loaded.lock().unwrap().push(k);
                Ok(&ms[k])
            })
            .unwrap();
            let mut got = loaded.into_inner().unwrap();
            got.sort();
            assert_eq!(got, want, "tile {tile}");
        }
    }

    #[test]
    fn wrong_tiles_are_refused_by_name() {
        let g = grid();
        let ms: Vec<Fields> = (0..4).map(|k| member(&[8 + k, 9, 7], &g)).collect();
        let ids: Vec<String> = (0..4).map(|k| format!("m{k}")).collect();
        let tile = |blocks, t| compute_tile(&ids, 0.5, blocks, t, |k| Ok(&ms[k]));
        let tiles: Vec<PairTile> = (0..3).map(|t| tile(2, t).unwrap()).collect();
        let why = |e: FeaturesError| e.to_string();
        assert!(why(tile(5, 0).unwrap_err()).contains("give between 1 and 4 blocks"));
        assert!(why(tile(2, 3).unwrap_err()).contains("2 blocks make 3 tiles"));
        let e = assemble([&tiles[0], &tiles[2]]).unwrap_err();
        assert!(why(e).starts_with("tile 1: it is missing"));
        let e = assemble([&tiles[0], &tiles[1], &tiles[1]]).unwrap_err();
        assert_eq!(why(e), "tile 1: it is given twice");
        let other = tile(1, 0).unwrap();
        let e = assemble([&tiles[0], &other]).unwrap_err();
        assert!(why(e).contains("another database"));
        let mut short = tiles[1].clone();
        short.sums.pop();
        let e = assemble([&tiles[0], &short, &tiles[2]]).unwrap_err();
        assert!(why(e).contains("recompute it"));
        // A member on another grid is named in a tile as in the whole build.
        let odd = Fields {
            grid: Grid2 { nx: g.nx - 1, ..g },
            ..ms[0].clone()
        };
        let e = compute_tile(&ids, 0.5, 2, 2, |k| Ok(if k == 3 { &odd } else { &ms[k] }));
        assert!(
            matches!(e, Err(FeaturesError::GridMismatch { member, first, .. }) if member == "m3" && first == "m0")
        );
    }
}

//! wavedb: editing water animation with a database of 2D simulations, after Chiba, Dobashi &
//! Yamamoto, "Editing Water Animation by Using Database".
//!
//! The library does the work; the `wavedb` binary is a thin CLI over [`app`], [`edit`] and
//! [`submit`]. Layers, from the bottom, each importing only those below it (ARCHITECTURE.md;
//! `tests/tidy.rs` checks it): helpers ([`codec`], [`params`], [`node`], [`durable`], [`vtk`]); pure
//! kernels ([`mps`], [`field`], [`selection`], [`features`], [`mesh`], [`render`], [`study`]);
//! stage kinds that adapt them ([`stages`]); the pipeline format ([`pipeline`]) and the store
//! ([`cache`]); the engine that expands and schedules nodes ([`engine`]); the commands
//! ([`app`]); the editor ([`edit`]) and the cluster submitter ([`submit`]).

pub mod app;
pub mod cache;
pub mod codec;
pub mod durable;
pub mod edit;
pub mod engine;
pub mod features;
pub mod field;
pub mod mesh;
pub mod mps;
pub mod node;
pub mod params;
pub mod pipeline;
pub mod render;
pub mod selection;
pub mod stages;
pub mod study;
pub mod submit;
pub mod vtk;

/// What unit tests share.
#[cfg(test)]
pub(crate) mod testing {
    /// Runs `f` on a pool of `threads` threads: kernels are checked to give the same bits on
    /// one thread as on two.
    pub(crate) fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool")
            .install(f)
    }
}

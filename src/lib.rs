//! wavedb: editing water animation with a database of 2D simulations
//! (Chiba, Dobashi & Yamamoto, "Editing Water Animation by Using Database").

pub mod codec;
pub mod features;
pub mod field;
pub mod mesh;
pub mod mps;
pub mod params;
pub mod render;
pub mod selection;

//! The fluidized beds: the flow step and what it is made of.
//!
//! * [`flow_step`]: the bed, one flow step at a time, and its statistics windows.
//! * [`hard_sphere_step`]: a flow step's collisions in time order (the bed's particle store); [`event_queue`]: its calendar of events.
//! * [`soft_sphere_step`]: the linear spring–dashpot alternative, in substeps.
//! * [`particle`]: what the event loop reads of a particle, in one cache line.
//! * [`neighbours`]: Verlet lists from a cell list.
//! * [`gas`]: the gas on a staggered grid (2D or 3D), pressure correction; [`pressure_solve`]: its MIC(0)-CG.
//! * [`drag`]: the drag closures; [`coupling`]: porosity, gas at a particle, drag back to the grid.
//! * [`placement`]: the initial positions.
//! * [`phase_times`], [`progress`]: wall time per phase, the progress bar; [`snapshot_image`]: pictures of the bed (front view, solids fraction through the depth, legend).

pub mod coupling;
pub mod drag;
pub mod event_queue;
pub mod flow_step;
pub mod gas;
pub mod hard_sphere_step;
pub mod kinetic_state;
pub mod neighbours;
pub mod particle;
pub mod phase_times;
pub mod placement;
pub mod pressure_solve;
pub mod progress;
pub mod snapshot_image;
pub mod soft_sphere_step;

pub use flow_step::*;

//! Training the gain schedule (the paper's sections II.A, II.C and III.B): particle swarm
//! optimisation over simulated landings, and the neural network that interpolates its results.
//!
//! - [`pso`]: the paper's PSO (eqs. 4, 5), observed every generation.
//! - [`cost`]: the landing cost, eq. 3.
//! - [`campaign`]: the descent and the 25 tracking PSO runs, and the network over them.
//! - [`nn_fit`]: the network's fit.
//! - [`plots`]: the paper's Fig. 4 and Table I, and the network's surfaces, as PNG.

pub mod campaign;
pub mod cost;
pub mod nn_fit;
pub mod plots;
pub mod pso;

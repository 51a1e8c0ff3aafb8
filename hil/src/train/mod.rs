//! Training the gain schedule (the paper's sections II.A, II.C and III.B): particle swarm
//! optimisation over simulated landings, and the neural network that interpolates its results.

pub mod cost;
pub mod nn_fit;
pub mod pso;

//! Helpers the learners' tests share.

use crate::config::{BcConfig, Config};
use crate::rl::algorithms::Bc;
use burn::tensor::{Device, Tensor, TensorData};

pub(crate) use crate::ops::vals;

/// A tensor (rows, columns) of `v` on the CPU.
pub fn t2(v: &[f32], shape: [usize; 2]) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), shape), &Device::flex())
}

/// configs/reference_recipe.toml's [bc]: SPEC's student.
pub fn reference() -> BcConfig {
    Config::from_toml(include_str!("../../configs/reference_recipe.toml")).unwrap().bc
}

/// A `Bc` of the default configuration but for its [bc].
pub fn bc_of(b: &BcConfig, dev: &Device) -> Bc {
    Bc::new(&Config { bc: b.clone(), ..Config::default() }, dev)
}

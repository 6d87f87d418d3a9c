// What the joint-space physics stages (dynamics.wgsl, solve.wgsl) bind alike, after tree.wgsl's dims
// (0) and bodies (1): the dofs at 2, the physics options at 3, the state's qpos at 4 and qvel at 5.

//!include shared/tree.wgsl
//!include shared/linalg.wgsl

@group(0) @binding(2) var<storage, read_write> dofs: array<Dof>;
@group(0) @binding(3) var<storage, read_write> opt: Opt;
@group(0) @binding(4) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(5) var<storage, read_write> qvel: array<f32>;

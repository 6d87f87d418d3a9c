// What the two IK stages share: their first bindings and the outer product of the damped least
// squares step dq = J^T (J J^T + lambda^2 I)^-1 dx, which src/sim/ik.rs writes out for the model's
// tree with the hand Jacobian in registers (CPU twin: src/twin/ik.rs, dls).

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;
@group(0) @binding(2) var<storage, read_write> opt: IkOpt;
@group(0) @binding(3) var<storage, read_write> qpos: array<f32>;

fn outer(a: vec3<f32>, b: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(a * b.x, a * b.y, a * b.z);
}

// Quaternions are vec4<f32>(w, x, y, z), scalar first, as everywhere in grasp-gpu.
// CPU twin: src/twin/math.rs (same formulas, same order of operations).

fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(
        a.x * b.x - a.y * b.y - a.z * b.z - a.w * b.w,
        a.x * b.y + a.y * b.x + a.z * b.w - a.w * b.z,
        a.x * b.z - a.y * b.w + a.z * b.x + a.w * b.y,
        a.x * b.w + a.y * b.z - a.z * b.y + a.w * b.x,
    );
}

// Rotates v by the unit quaternion q: v + 2 w (u x v) + 2 u x (u x v), u = vector part.
fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let u = q.yzw;
    let t = 2.0 * cross(u, v);
    return v + q.x * t + cross(u, t);
}

// Rotation by `angle` (rad) about the unit `axis`.
fn quat_axis_angle(axis: vec3<f32>, angle: f32) -> vec4<f32> {
    let h = 0.5 * angle;
    let s = sin(h);
    return vec4<f32>(cos(h), axis * s);
}

// The inverse rotation of a unit quaternion.
fn quat_conj(q: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(q.x, -q.yzw);
}

fn quat_normalize(q: vec4<f32>) -> vec4<f32> {
    return q / sqrt(dot(q, q));
}

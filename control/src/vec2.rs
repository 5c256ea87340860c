//! Plane vectors and the direction helpers of spec §1 (`e`, `e_perp`, `cross`).

/// A plane vector in the map frame (metres or metres per second).
pub type Vec2 = nalgebra::Vector2<f64>;

/// Unit vector at angle `phi`: `(cos phi, sin phi)`.
#[inline]
pub fn e(phi: f64) -> Vec2 {
    let (s, c) = phi.sin_cos();
    Vec2::new(c, s)
}

/// Unit vector perpendicular to `e(phi)`, counter-clockwise: `(-sin phi, cos phi)`.
#[inline]
pub fn e_perp(phi: f64) -> Vec2 {
    let (s, c) = phi.sin_cos();
    Vec2::new(-s, c)
}

/// Scalar cross product `u_x w_y - u_y w_x`.
#[inline]
pub fn cross(u: &Vec2, w: &Vec2) -> f64 {
    u.x * w.y - u.y * w.x
}

/// Length and direction of `r`: `(|r|, r / |r|)`, with the direction `+x` for the zero vector
/// (the direction of `bearing(0) = atan2(0, 0) = 0`).
#[inline]
pub fn length_and_direction(r: Vec2) -> (f64, Vec2) {
    let l = r.norm();
    (l, if l > 0.0 { r * (1.0 / l) } else { Vec2::new(1.0, 0.0) })
}

/// Bearing of a vector, `atan2(y, x)`.
#[inline]
pub fn bearing(v: &Vec2) -> f64 {
    v.y.atan2(v.x)
}

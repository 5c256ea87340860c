//! Positions in MAVLink messages to map coordinates and back.
//!
//! Local: MAVLink LOCAL_NED has x north, y east; the map is ENU, so map x = NED y and map y =
//! NED x (`formation_hal::mavlink::frames`). Global: latitude and longitude relative to the
//! configured geodetic origin of the map, by the local flat-earth approximation (good to
//! centimetres over a site of a few kilometres).

use formation_control::vec2::Vec2;
use formation_hal::mavlink::frames;

/// Mean Earth radius, m.
const EARTH_RADIUS: f64 = 6_371_008.8;

/// A map point from LOCAL_NED north and east, m.
pub fn from_local_ned(north: f64, east: f64) -> Vec2 {
    let (x, y, _) = frames::ned_to_enu(north, east, 0.0);
    Vec2::new(x, y)
}

/// LOCAL_NED (north, east) of a map point, m.
pub fn to_local_ned(p: Vec2) -> (f64, f64) {
    let (n, e, _) = frames::enu_to_ned(p.x, p.y, 0.0);
    (n, e)
}

/// A map point from latitude and longitude in degrees, relative to `origin` (lat, lon, alt).
pub fn from_global(lat: f64, lon: f64, origin: [f64; 3]) -> Vec2 {
    let (lat0, lon0) = (origin[0].to_radians(), origin[1].to_radians());
    let north = (lat.to_radians() - lat0) * EARTH_RADIUS;
    let east = (lon.to_radians() - lon0) * EARTH_RADIUS * lat0.cos();
    from_local_ned(north, east)
}

/// Latitude and longitude in degrees of a map point, relative to `origin`.
pub fn to_global(p: Vec2, origin: [f64; 3]) -> (f64, f64) {
    let (north, east) = to_local_ned(p);
    let (lat0, lon0) = (origin[0].to_radians(), origin[1].to_radians());
    let lat = lat0 + north / EARTH_RADIUS;
    let lon = lon0 + east / (EARTH_RADIUS * lat0.cos());
    (lat.to_degrees(), lon.to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_and_global_round_trip() {
        let p = Vec2::new(12.5, -3.25);
        let (n, e) = to_local_ned(p);
        assert_eq!((n, e), (-3.25, 12.5));
        assert!((from_local_ned(n, e) - p).norm() < 1e-12);
        let origin = [47.397742, 8.545594, 488.0];
        let (lat, lon) = to_global(p, origin);
        assert!((from_global(lat, lon, origin) - p).norm() < 1e-6);
        // 1e-5 degrees of latitude is about 1.11 m north.
        let q = from_global(origin[0] + 1e-5, origin[1], origin);
        assert!(q.x.abs() < 1e-9 && (q.y - 1.112).abs() < 0.01, "{q:?}");
    }
}

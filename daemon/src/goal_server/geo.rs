//! Positions in MAVLink messages to map coordinates and back.
//!
//! Local: MAVLink LOCAL_NED has x north, y east; the map is ENU, so map x = NED y and map y =
//! NED x (`formation_hal::mavlink::frames`). Global: latitude and longitude on the map's
//! tangent plane at `[map] origin` (WGS84, `formation_hal::geo`), the frame the vehicles'
//! positions are put in too.

use formation_config::GeoPoint;
use formation_control::vec2::Vec2;
use formation_hal::geo::MapProjection;
use formation_hal::mavlink::frames;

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

/// A map point from latitude and longitude in degrees, on the map of `origin`.
pub fn from_global(lat: f64, lon: f64, origin: GeoPoint) -> Vec2 {
    MapProjection::new(origin).to_map(GeoPoint { lat, lon, alt: origin.alt })
}

/// Latitude and longitude in degrees of a map point, on the map of `origin`.
pub fn to_global(p: Vec2, origin: GeoPoint) -> (f64, f64) {
    let g = MapProjection::new(origin).to_geodetic(p, origin.alt);
    (g.lat, g.lon)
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
        let origin = GeoPoint { lat: 47.397742, lon: 8.545594, alt: 488.0 };
        let (lat, lon) = to_global(p, origin);
        assert!((from_global(lat, lon, origin) - p).norm() < 1e-6);
        // 1e-5 degrees of latitude is about 1.11 m north.
        let q = from_global(origin.lat + 1e-5, origin.lon, origin);
        assert!(q.x.abs() < 1e-9 && (q.y - 1.112).abs() < 0.01, "{q:?}");
    }
}

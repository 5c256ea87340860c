//! The map frame on the Earth.
//!
//! The map is the east-north plane of the local tangent frame at `[map] origin` on the WGS84
//! ellipsoid (x east, y north, m): [`MapProjection`] converts with the `map_3d` crate.
//!
//! ArduPilot relates its LOCAL_NED to latitude and longitude by its own flat-earth rule about
//! the EKF origin (`Location::offset` and `Location::get_distance_NE`: a sphere of radius
//! 6378100 m, the east scale taken at the mean latitude). That rule is not the ellipsoid's: what
//! ArduPilot calls 1 km north is 998.3 m on WGS84 at 45 degrees latitude (998.7 m at 47.4). To
//! place a vehicle on the map, its
//! LOCAL_NED position is first turned back into the latitude and longitude its EKF means
//! ([`ardupilot_offset`]), then projected onto the map. Its heading (yaw from true north) is
//! turned by the angle between true north at the vehicle and the map's y axis (meridian
//! convergence: 1.1e-4 rad 1 km east of the origin at 45 degrees).

use core::f64::consts::FRAC_PI_2;
use formation_config::GeoPoint;
use formation_control::angle::wrap;
use formation_control::kinematics::Pose;
use formation_control::vec2::Vec2;
use map_3d::Ellipsoid;

/// ArduPilot's `LOCATION_SCALING_FACTOR * 1e7`: metres per degree of latitude (and of longitude
/// at the equator), a sphere of 6378100 m (its `RADIUS_OF_EARTH`).
pub const ARDUPILOT_METRES_PER_DEGREE: f64 = 111_318.845_021_450_34;

/// The point `north` and `east` metres from `origin` by ArduPilot's rule (`Location::offset`):
/// the latitude and longitude that a LOCAL_NED position about EKF origin `origin` stands for.
/// The altitude is the origin's.
pub fn ardupilot_offset(origin: GeoPoint, north: f64, east: f64) -> GeoPoint {
    let dlat = north / ARDUPILOT_METRES_PER_DEGREE;
    let lon_scale = longitude_scale(origin.lat + 0.5 * dlat);
    GeoPoint {
        lat: origin.lat + dlat,
        lon: wrap_degrees(origin.lon + east / (ARDUPILOT_METRES_PER_DEGREE * lon_scale)),
        alt: origin.alt,
    }
}

/// North and east metres from `origin` to `p` by ArduPilot's rule (`Location::get_distance_NE`),
/// the inverse of [`ardupilot_offset`] to a few micrometres over a site.
pub fn ardupilot_distance_ne(origin: GeoPoint, p: GeoPoint) -> (f64, f64) {
    let north = (p.lat - origin.lat) * ARDUPILOT_METRES_PER_DEGREE;
    let east =
        wrap_degrees(p.lon - origin.lon) * ARDUPILOT_METRES_PER_DEGREE * longitude_scale(0.5 * (origin.lat + p.lat));
    (north, east)
}

/// ArduPilot's `longitude_scale`: the cosine of the latitude, at least 0.01.
fn longitude_scale(lat_deg: f64) -> f64 {
    lat_deg.to_radians().cos().max(0.01)
}

/// A longitude difference or value wrapped to (-180, 180] degrees.
fn wrap_degrees(d: f64) -> f64 {
    let w = (d + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

/// The map's tangent plane at its geodetic origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapProjection {
    origin: GeoPoint,
}

impl MapProjection {
    /// The plane at `origin`.
    pub fn new(origin: GeoPoint) -> Self {
        Self { origin }
    }

    /// The map's origin.
    pub fn origin(&self) -> GeoPoint {
        self.origin
    }

    /// Map coordinates (x east, y north, m) of `p`.
    pub fn to_map(&self, p: GeoPoint) -> Vec2 {
        let o = self.origin;
        let (e, n, _) = map_3d::geodetic2enu(
            p.lat.to_radians(),
            p.lon.to_radians(),
            p.alt,
            o.lat.to_radians(),
            o.lon.to_radians(),
            o.alt,
            Ellipsoid::WGS84,
        );
        Vec2::new(e, n)
    }

    /// The point at map coordinates `q` at altitude `alt` (m, as the origin's).
    pub fn to_geodetic(&self, q: Vec2, alt: f64) -> GeoPoint {
        let o = self.origin;
        // The tangent plane drops below the ellipsoid away from the origin: find the point of
        // the plane's (east, north) at the asked altitude by one correction of the height.
        let geo = |up: f64| {
            let (lat, lon, h) =
                map_3d::enu2geodetic(q.x, q.y, up, o.lat.to_radians(), o.lon.to_radians(), o.alt, Ellipsoid::WGS84);
            (lat.to_degrees(), lon.to_degrees(), h)
        };
        let (_, _, h) = geo(alt - o.alt);
        let (lat, lon, _) = geo(2.0 * (alt - o.alt) - (h - o.alt));
        GeoPoint { lat, lon, alt }
    }
}

/// How one MAVLink vehicle's LOCAL_NED is put into the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleFrame {
    /// One shared local frame (`[map] frame = "local"`): the vehicle's EKF origin is the map
    /// origin, LOCAL_NED north is map y and east is map x.
    Shared,
    /// By geodesy, from the vehicle's own EKF origin.
    Geodetic {
        /// The vehicle's EKF origin (GPS_GLOBAL_ORIGIN).
        ekf_origin: GeoPoint,
        /// The map.
        map: MapProjection,
    },
}

impl VehicleFrame {
    /// The map pose of a vehicle at LOCAL_NED `(north, east, down)` with NED yaw `yaw_ned`
    /// (from true north, clockwise).
    pub fn pose(&self, north: f64, east: f64, down: f64, yaw_ned: f64) -> Pose {
        match *self {
            VehicleFrame::Shared => crate::mavlink::frames::pose_from_ned(north, east, yaw_ned),
            VehicleFrame::Geodetic { ekf_origin, map } => {
                let mut at = ardupilot_offset(ekf_origin, north, east);
                at.alt = ekf_origin.alt - down;
                let p = map.to_map(at);
                // True north at the vehicle, in the map: toward a point 10 m north of it.
                let ahead = map.to_map(GeoPoint { lat: at.lat + 10.0 / ARDUPILOT_METRES_PER_DEGREE, ..at });
                let d = ahead - p;
                let convergence = d.y.atan2(d.x) - FRAC_PI_2;
                Pose::new(p.x, p.y, wrap(FRAC_PI_2 - yaw_ned + convergence))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ZURICH: GeoPoint = GeoPoint { lat: 47.397742, lon: 8.545594, alt: 488.0 };

    #[test]
    fn projection_round_trips_and_matches_known_distances() {
        let map = MapProjection::new(ZURICH);
        assert!(map.to_map(ZURICH).norm() < 1e-9);
        for (x, y) in [(12.5, -3.25), (-800.0, 1500.0), (3000.0, 2000.0)] {
            let q = Vec2::new(x, y);
            let p = map.to_geodetic(q, ZURICH.alt);
            assert!((p.alt - ZURICH.alt).abs() < 1e-9);
            assert!((map.to_map(p) - q).norm() < 1e-6, "{q:?} -> {p:?} -> {:?}", map.to_map(p));
        }
        // One arc-second of latitude at 47.4 degrees is 30.88 m on WGS84 (meridian radius
        // 6 367 km), not the 30.92 m of ArduPilot's sphere.
        let n = map.to_map(GeoPoint { lat: ZURICH.lat + 1.0 / 3600.0, ..ZURICH });
        assert!((n.y - 30.88).abs() < 0.01 && n.x.abs() < 1e-6, "{n:?}");
    }

    #[test]
    fn ardupilot_rule_round_trips_and_differs_from_the_ellipsoid() {
        for (n, e) in [(0.0, 0.0), (2.0, -1.5), (-950.0, 420.0), (5000.0, 5000.0)] {
            let p = ardupilot_offset(ZURICH, n, e);
            let (n2, e2) = ardupilot_distance_ne(ZURICH, p);
            assert!((n2 - n).abs() < 1e-6 && (e2 - e).abs() < 1e-6, "{n} {e} -> {n2} {e2}");
        }
        // 1 km north by ArduPilot's sphere is 1.18 m less on the ellipsoid here: the meridian
        // arc is 111 178.6 m per degree at 47.4 degrees against the sphere's 111 318.8 m, less
        // 0.08 m for the 488 m of altitude.
        let p = ardupilot_offset(ZURICH, 1000.0, 0.0);
        let q = MapProjection::new(ZURICH).to_map(p);
        assert!((1000.0 - q.y - 1.184).abs() < 0.005 && q.x.abs() < 1e-6, "{q:?}");
        assert_eq!(wrap_degrees(190.0), -170.0);
        assert_eq!(wrap_degrees(-180.0), 180.0);
    }

    #[test]
    fn a_vehicle_with_its_own_ekf_origin_lands_where_it_is() {
        // The map origin, and a vehicle whose EKF origin (its home) is 2 m east and 1 m north
        // of it, standing 3 m north of its home facing east.
        let map = MapProjection::new(ZURICH);
        let home = ardupilot_offset(ZURICH, 1.0, 2.0);
        let frame = VehicleFrame::Geodetic { ekf_origin: home, map };
        let p = frame.pose(3.0, 0.0, 0.0, FRAC_PI_2);
        // ArduPilot's metres are the sphere's: on WGS84 at altitude h they scale by the meridian
        // radius M + h and the prime-vertical radius N + h over ArduPilot's 6378100 m.
        let (a, e2, h, r) = (6_378_137.0_f64, 0.006_694_379_990_14_f64, ZURICH.alt, 6_378_100.0);
        let s = ZURICH.lat.to_radians().sin().powi(2);
        let m = (a * (1.0 - e2) / (1.0 - e2 * s).powf(1.5) + h) / r;
        let n = (a / (1.0 - e2 * s).sqrt() + h) / r;
        assert!((p.x - 2.0 * n).abs() < 1e-5 && (p.y - 4.0 * m).abs() < 1e-5, "{p:?} vs {} {}", 2.0 * n, 4.0 * m);
        assert!(p.theta.abs() < 1e-6, "{p:?}");
        // Shared: LOCAL_NED is the map.
        let s = VehicleFrame::Shared.pose(3.0, 0.0, 0.0, FRAC_PI_2);
        assert!((s.x - 0.0).abs() < 1e-12 && (s.y - 3.0).abs() < 1e-12);
        // 1 km east the meridians converge by about 1.16e-4 rad: north turns to the left.
        let far = VehicleFrame::Geodetic { ekf_origin: ardupilot_offset(ZURICH, 0.0, 1000.0), map };
        let q = far.pose(0.0, 0.0, 0.0, 0.0);
        let expected = (1000.0 / 6_378_100.0 / ZURICH.lat.to_radians().cos()) * ZURICH.lat.to_radians().sin();
        assert!((q.theta - FRAC_PI_2 - expected).abs() < 1e-5, "{} vs {}", q.theta - FRAC_PI_2, expected);
    }
}

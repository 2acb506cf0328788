//! Serde for mm-core's tagged points and vectors, which do not implement serde themselves:
//! each is written as `[x, y]` in the unit of its space.

use mm_core::{Point2, Space, Vector2};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// One point as `[x, y]`.
pub(crate) mod point {
    use super::*;

    pub(crate) fn serialize<S: Space, Ser: Serializer>(
        p: &Point2<S>,
        ser: Ser,
    ) -> Result<Ser::Ok, Ser::Error> {
        [p.x, p.y].serialize(ser)
    }

    pub(crate) fn deserialize<'de, S: Space, D: Deserializer<'de>>(de: D) -> Result<Point2<S>, D::Error> {
        let [x, y] = <[f64; 2]>::deserialize(de)?;
        Ok(Point2::new(x, y))
    }
}

/// One vector as `[x, y]`.
pub(crate) mod vector {
    use super::*;

    pub(crate) fn serialize<S: Space, Ser: Serializer>(
        v: &Vector2<S>,
        ser: Ser,
    ) -> Result<Ser::Ok, Ser::Error> {
        [v.x, v.y].serialize(ser)
    }

    pub(crate) fn deserialize<'de, S: Space, D: Deserializer<'de>>(de: D) -> Result<Vector2<S>, D::Error> {
        let [x, y] = <[f64; 2]>::deserialize(de)?;
        Ok(Vector2::new(x, y))
    }
}

/// A list of points as `[[x, y], …]`.
pub(crate) mod points {
    use super::*;

    pub(crate) fn serialize<S: Space, Ser: Serializer>(
        points: &[Point2<S>],
        ser: Ser,
    ) -> Result<Ser::Ok, Ser::Error> {
        ser.collect_seq(points.iter().map(|p| [p.x, p.y]))
    }

    pub(crate) fn deserialize<'de, S: Space, D: Deserializer<'de>>(
        de: D,
    ) -> Result<Vec<Point2<S>>, D::Error> {
        let raw = Vec::<[f64; 2]>::deserialize(de)?;
        Ok(raw.into_iter().map(|[x, y]| Point2::new(x, y)).collect())
    }
}

/// An optional point as `[x, y]` or `null`.
pub(crate) mod option_point {
    use super::*;

    pub(crate) fn serialize<S: Space, Ser: Serializer>(
        p: &Option<Point2<S>>,
        ser: Ser,
    ) -> Result<Ser::Ok, Ser::Error> {
        p.map(|p| [p.x, p.y]).serialize(ser)
    }

    pub(crate) fn deserialize<'de, S: Space, D: Deserializer<'de>>(
        de: D,
    ) -> Result<Option<Point2<S>>, D::Error> {
        Ok(Option::<[f64; 2]>::deserialize(de)?.map(|[x, y]| Point2::new(x, y)))
    }
}

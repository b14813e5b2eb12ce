//! The most similar places of a pose: in a row of identical rooms with
//! nothing to tell them apart, the best match of a room's centre is the
//! centre of another room, seen at the same heading.

use worldgen::{Family, MOST_SIMILAR, Params, ambiguity, generate};

#[test]
fn the_most_similar_place_of_a_room_centre_is_another_room_centre() {
    let params = Params {
        landmarks: 0,
        units: 5,
        ..Params::defaults(Family::Offices, 3)
    };
    let g = generate(Family::Offices, &params).unwrap();
    let (p, yaw) = g.probe;
    let a = &g.ambiguity;
    assert_eq!(a.most_similar.len(), MOST_SIMILAR);
    assert!(
        a.most_similar
            .windows(2)
            .all(|w| w[0].scan_distance <= w[1].scan_distance),
        "{:?}",
        a.most_similar
    );
    let best = a.most_similar[0];
    // A look-alike: within the slack of the pose's own grid match.
    assert!(
        best.scan_distance <= a.self_distance + worldgen::AMBIGUITY_MATCH_SLACK,
        "{best:?} against self {}",
        a.self_distance
    );
    let home = g.units.iter().position(|u| u.contains(p)).unwrap();
    let other = g.units.iter().position(|u| u.contains(best.position));
    assert!(
        other.is_some_and(|k| k != home),
        "{best:?} is not in another room (probe in room {home})"
    );
    // At the same place of that room, facing the same way.
    let (u, v) = (g.units[home], g.units[other.unwrap()]);
    let offset = (p - u.min) - (best.position - v.min);
    assert!(offset.length() <= 0.5, "{offset:?}");
    let turn = (best.yaw - yaw).rem_euclid(std::f64::consts::TAU);
    assert!(turn.min(std::f64::consts::TAU - turn) <= 0.21, "{turn}");
}

#[test]
fn a_unique_view_still_has_a_most_similar_candidate_that_is_no_look_alike() {
    let params = Params {
        units: 1,
        landmarks: 1,
        ..Params::defaults(Family::Offices, 5)
    };
    let g = generate(Family::Offices, &params).unwrap();
    let a = ambiguity(&g.world, g.probe);
    assert_eq!(a, g.ambiguity, "the measurement is repeatable");
    assert_eq!(a.places, 0);
    let best = a.most_similar[0];
    assert!(best.scan_distance > a.self_distance + worldgen::AMBIGUITY_MATCH_SLACK);
}

//! The scores the paper reports, so that a report can put them beside ours: the mean
//! D4RL-normalised score over five seeds of Tables 1 (Gym-MuJoCo), 2 (AntMaze) and 3 (Adroit) of
//! "Efficient Offline RL via Peer-Influenced Constraint", and of Table 6's walker2d rows (the
//! appendix's Gym-MuJoCo table, whose other rows repeat Table 1's), for the algorithms peerrl has
//! (the tables' SAC-RND, MSG, SAC-BC-N, RORL, EPIC-I and EPIC-II columns are left out). A dash in
//! a table is a score the paper does not give.

/// A dash in a table: a score the paper does not give.
const DASH: f64 = f64::NAN;

/// One of the paper's tables: its columns peerrl has, in the paper's order and as peerrl names
/// the algorithms, and a row of scores per task.
struct Table {
    algos: &'static [&'static str],
    rows: &'static [(&'static str, &'static [f64])],
}

/// Tables 1 (Gym-MuJoCo), 2 (AntMaze), 3 (Adroit) and 6 (walker2d, which Table 1 lacks).
const TABLES: [Table; 4] = [
    Table {
        algos: &[
            "td3-bc", "iql", "cql", "prdc", "sac-n", "edac", "pic-td3", "epic",
        ],
        rows: &[
            (
                "halfcheetah-random",
                &[30.9, 19.5, 31.1, 26.9, 28.0, 28.4, 25.3, 28.9],
            ),
            (
                "halfcheetah-medium",
                &[54.7, 50.0, 46.9, 63.5, 67.5, 65.9, 68.4, 68.9],
            ),
            (
                "halfcheetah-expert",
                &[93.4, 95.5, 97.3, DASH, 105.2, 106.8, 104.2, 107.9],
            ),
            (
                "halfcheetah-medium-expert",
                &[89.1, 92.7, 95.0, 94.5, 107.1, 106.3, 99.8, 103.8],
            ),
            (
                "halfcheetah-medium-replay",
                &[45.0, 42.1, 45.3, 55.0, 63.9, 61.3, 63.1, 64.8],
            ),
            (
                "halfcheetah-full-replay",
                &[75.0, 75.0, 76.9, DASH, 84.5, 84.6, 83.7, 87.3],
            ),
            (
                "hopper-random",
                &[8.5, 10.1, 5.3, 26.8, 31.3, 25.3, 25.4, 27.9],
            ),
            (
                "hopper-medium",
                &[60.9, 65.2, 61.9, 100.3, 100.3, 101.6, 100.7, 102.2],
            ),
            (
                "hopper-expert",
                &[109.6, 108.8, 106.5, DASH, 110.3, 110.1, 111.8, 112.2],
            ),
            (
                "hopper-medium-expert",
                &[87.8, 85.5, 96.9, 109.2, 110.1, 110.7, 105.6, 112.3],
            ),
            (
                "hopper-medium-replay",
                &[55.1, 89.6, 86.3, 100.1, 101.8, 102.8, 100.5, 102.0],
            ),
            (
                "hopper-full-replay",
                &[97.9, 104.4, 101.9, DASH, 102.9, 105.4, 105.8, 107.6],
            ),
        ],
    },
    Table {
        algos: &["td3-bc", "iql", "cql", "prdc", "pic-td3", "epic"],
        rows: &[
            ("antmaze-umaze", &[66.3, 83.3, 74.0, 98.8, 96.4, 98.6]),
            (
                "antmaze-umaze-diverse",
                &[53.8, 70.6, 84.0, 90.0, 91.1, 94.3],
            ),
            ("antmaze-medium-play", &[26.5, 64.6, 61.2, 82.8, 79.3, 88.1]),
            (
                "antmaze-medium-diverse",
                &[25.9, 61.7, 53.7, 78.8, 77.9, 83.8],
            ),
            ("antmaze-large-play", &[0.0, 42.5, 15.8, 54.8, 55.7, 65.9]),
            (
                "antmaze-large-diverse",
                &[0.0, 27.6, 14.9, 50.0, 53.2, 66.9],
            ),
        ],
    },
    Table {
        algos: &["bc", "td3-bc", "iql", "cql", "edac", "pic-td3", "epic"],
        rows: &[
            ("pen-human", &[34.4, 81.8, 81.5, 37.5, 51.2, 84.7, 111.7]),
            ("pen-cloned", &[56.9, 61.4, 77.2, 39.2, 68.2, 80.2, 94.6]),
            (
                "pen-expert",
                &[85.1, 146.0, 133.6, 107.0, 122.8, 133.7, 150.9],
            ),
            ("door-human", &[0.5, -0.1, 3.1, 9.9, 10.7, 3.7, 12.9]),
            ("door-cloned", &[-0.1, 0.1, 0.8, 0.4, 9.6, 2.1, 7.1]),
            (
                "door-expert",
                &[34.9, 84.6, 105.3, 101.5, -0.3, 105.6, 108.4],
            ),
            ("hammer-human", &[1.5, 0.4, 2.5, 4.4, 0.8, 4.9, 9.2]),
            ("hammer-cloned", &[0.8, 0.8, 1.1, 2.1, 0.3, 2.4, 12.7]),
            (
                "hammer-expert",
                &[125.6, 117.0, 129.6, 86.7, 0.2, 121.7, 130.4],
            ),
            ("relocate-human", &[0.0, -0.2, 0.1, 0.2, 0.1, 0.5, 2.7]),
            ("relocate-cloned", &[-0.1, -0.1, 0.2, -0.1, 0.0, 0.3, 1.1]),
            (
                "relocate-expert",
                &[101.3, 107.3, 106.5, 95.0, -0.3, 105.7, 108.4],
            ),
        ],
    },
    Table {
        algos: &["prdc", "sac-n", "edac", "pic-td3", "epic"],
        rows: &[
            ("walker2d-random", &[5.0, 21.7, 16.6, 14.6, 22.4]),
            ("walker2d-medium", &[85.2, 87.9, 92.5, 94.9, 95.9]),
            ("walker2d-expert", &[DASH, 107.4, 115.1, 114.6, 117.7]),
            (
                "walker2d-medium-expert",
                &[111.2, 116.7, 114.7, 114.4, 116.4],
            ),
            ("walker2d-medium-replay", &[92.0, 78.7, 87.1, 95.5, 95.2]),
            ("walker2d-full-replay", &[DASH, 94.6, 99.8, 103.0, 107.4]),
        ],
    },
];

/// The paper's task name of a dataset: D4RL's name without its version (`hopper-medium-v2`,
/// `pen-expert-v1`), as the tables name tasks.
fn task_name(dataset: &str) -> &str {
    match dataset.rsplit_once("-v") {
        Some((task, version))
            if !version.is_empty() && version.bytes().all(|b| b.is_ascii_digit()) =>
        {
            task
        }
        _ => dataset,
    }
}

/// The paper's score for `algo` on the dataset named `dataset` (a D4RL name with or without its
/// version), if its tables give one.
pub fn paper_score(dataset: &str, algo: &str) -> Option<f64> {
    let task = task_name(dataset);
    TABLES.iter().find_map(|table| {
        let (_, row) = table.rows.iter().find(|(name, _)| *name == task)?;
        let column = table.algos.iter().position(|a| *a == algo)?;
        Some(row[column]).filter(|score| !score.is_nan())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_are_found_by_task_with_or_without_version() {
        assert_eq!(paper_score("halfcheetah-medium", "td3-bc"), Some(54.7));
        assert_eq!(paper_score("hopper-medium-v2", "epic"), Some(102.2));
        assert_eq!(paper_score("antmaze-umaze-v2", "iql"), Some(83.3));
        assert_eq!(paper_score("pen-expert-v1", "bc"), Some(85.1));
        assert_eq!(paper_score("relocate-expert", "epic"), Some(108.4));
        assert_eq!(paper_score("walker2d-medium-v2", "pic-td3"), Some(94.9));
        assert_eq!(paper_score("walker2d-medium-replay", "sac-n"), Some(78.7));
    }

    #[test]
    fn every_row_has_a_score_or_a_dash_per_column() {
        for table in &TABLES {
            for (task, row) in table.rows {
                assert_eq!(row.len(), table.algos.len(), "{task}");
            }
        }
    }

    #[test]
    fn dashes_columns_and_tasks_the_paper_lacks_have_no_score() {
        assert_eq!(paper_score("hopper-expert", "prdc"), None);
        assert_eq!(paper_score("hopper-expert", "sac-n"), Some(110.3));
        assert_eq!(paper_score("halfcheetah-full-replay", "epic"), Some(87.3));
        assert_eq!(paper_score("walker2d-medium", "td3-bc"), None);
        assert_eq!(paper_score("walker2d-expert", "prdc"), None);
        assert_eq!(paper_score("pen-human", "sac-n"), None);
        assert_eq!(paper_score("lineworld-hard", "pic-td3"), None);
    }
}

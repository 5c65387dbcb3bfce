//! Dataset files, windows, splits and standardisation on small hand-made rollouts.

use buoy_dataset::{Meta, Rollouts, Standardizer, Windows, split_episodes};

fn meta() -> Meta {
    Meta {
        source: "env2".into(),
        env_config: "mu = 1.0\n".into(),
        policy_checkpoint: "runs/x/checkpoints/best".into(),
        policy_version: 42,
        seed: 7,
    }
}

/// Episodes of `lens[k]` rows; every value encodes (episode, step) so rows are recognisable.
fn rollouts(lens: &[usize]) -> Rollouts {
    let mut r = Rollouts::new(meta());
    for (e, &n) in lens.iter().enumerate() {
        for t in 0..n {
            let v = (e * 1000 + t) as f64;
            let u: [f64; 12] = std::array::from_fn(|i| v + i as f64 * 0.01);
            let l = [v, v + 0.5, v + 0.25];
            r.push(
                &u,
                &l,
                (t > 0).then(|| {
                    let i = t % 5;
                    (
                        buoy_sim::Action::Discrete(i as u32),
                        buoy_sim::action::PAPER.point(i).expect("five points"),
                    )
                }),
                e as i32,
                t as i32,
            );
        }
    }
    r
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("buoy-dataset-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("dir");
    d
}

#[test]
fn a_written_file_reads_back_identically() {
    let r = rollouts(&[5, 3]);
    let path = tmp("roundtrip").join("env2.safetensors");
    r.write(&path).expect("write");
    let back = Rollouts::read(&path).expect("read");
    assert_eq!(back, r);
    assert_eq!(back.episodes(), vec![(0, 5), (5, 3)]);
    assert_eq!(back.meta.policy_version, 42);
    assert_eq!(back.token(6)[12], 1001.0, "token = [u, l]");
}

#[test]
fn truncated_or_foreign_files_are_refused_clearly() {
    let r = rollouts(&[4]);
    let dir = tmp("bad");
    let path = dir.join("a.safetensors");
    r.write(&path).expect("write");
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..bytes.len() - 10]).expect("truncate");
    let err = Rollouts::read(&path).expect_err("refused").to_string();
    assert!(err.contains("truncated"), "{err}");
    std::fs::write(&path, b"hello").expect("junk");
    let err = Rollouts::read(&path).expect_err("refused").to_string();
    assert!(err.contains("not a safetensors file"), "{err}");
    // A safetensors file of something else.
    std::fs::write(
        &path,
        safetensors::serialize(
            Vec::<(String, safetensors::tensor::TensorView<'_>)>::new(),
            None,
        )
        .expect("st"),
    )
    .expect("write");
    let err = Rollouts::read(&path).expect_err("refused").to_string();
    assert!(err.contains("not a buoy-dataset-v1 file"), "{err}");
    let err = Rollouts::read(&dir.join("missing"))
        .expect_err("refused")
        .to_string();
    assert!(err.contains("missing"), "{err}");
    // A gap inside an episode is refused on write.
    let mut gap = rollouts(&[4]);
    gap.step[2] = 7;
    assert!(gap.write(&path).is_err());
}

#[test]
fn windows_end_at_every_row_with_a_target_and_pad_at_episode_starts() {
    let r = rollouts(&[4, 3]);
    let w = Windows::new(&r, &[0, 1], 3);
    // Episode 0 has 4 rows → 3 windows; episode 1 has 3 rows → 2 windows.
    assert_eq!(w.windows.len(), 5);
    assert_eq!(w.windows[0].rows, vec![None, None, Some(0)]);
    assert_eq!(w.windows[0].mask(), vec![0.0, 0.0, 1.0]);
    assert_eq!(w.windows[2].rows, vec![Some(0), Some(1), Some(2)]);
    // Episode 1 starts at row 4: its windows never reach back into episode 0.
    assert_eq!(w.windows[3].rows, vec![None, None, Some(4)]);
    assert_eq!(w.windows[4].rows, vec![None, Some(4), Some(5)]);
    let only_second = Windows::new(&r, &[1], 3);
    assert_eq!(only_second.windows.len(), 2);
}

#[test]
fn splits_are_by_episode_seeded_and_disjoint() {
    let (train, val) = split_episodes(20, 0.2, 3);
    assert_eq!((train.len(), val.len()), (16, 4));
    assert!(train.iter().all(|e| !val.contains(e)));
    assert_eq!(split_episodes(20, 0.2, 3), (train.clone(), val.clone()));
    assert_ne!(
        split_episodes(20, 0.2, 4).1,
        val,
        "another seed, another split"
    );
    assert_eq!(
        split_episodes(2, 0.01, 1).1.len(),
        1,
        "at least one validation episode"
    );
}

#[test]
fn standardisation_uses_the_rows_given_and_inverts() {
    let rows: Vec<[f32; 2]> = vec![[1.0, 10.0], [3.0, 10.0]];
    let s = Standardizer::fit(2, rows.iter().map(|r| &r[..]));
    assert_eq!(s.mean, vec![2.0, 10.0]);
    assert_eq!(s.std[0], 1.0);
    assert_eq!(
        s.std[1], 1e-6,
        "constant features get a floor, not a division by zero"
    );
    let mut v = [3.0f32, 10.0];
    s.apply(&mut v);
    assert_eq!(v, [1.0, 0.0]);
    s.invert(&mut v);
    assert_eq!(v, [3.0, 10.0]);
}

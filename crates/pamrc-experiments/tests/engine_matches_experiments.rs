//! The session engine of `pamrc-core` (what the server runs) and the experiments' own loop
//! give the same bits for the same protocol: the server's results equal in-process ones.
//! (Moved here from the engine's unit tests when the workspace split: the experiments'
//! protocol helpers live in this crate.)

use pamrc_core::pam::PamTwin;
use pamrc_core::reservoir::{Drive, Lambda, RidgeData, Signal};
use pamrc_core::rig::{Rig, RigReset};
use pamrc_core::session::{Engine, EngineConfig, LoadSchedule, PhaseKind, PhaseSpec};
use pamrc_experiments::protocol::{self, ClosedLoopSettings, ForcedBlock, ALL_SENSORS};
use pamrc_experiments::NoProgress;

fn config() -> EngineConfig {
    EngineConfig {
        sensors: ALL_SENSORS.iter().map(|s| s.to_string()).collect(),
        clamp_mpa: [0.0, 0.5],
        lambda: Lambda::Fixed(1e-4),
        per_rig: Vec::new(),
    }
}

/// The engine and the experiment code give the same bits for the same protocol.
#[test]
fn one_rig_matches_the_reservoir_loop() {
    let (wash, train, forced, closed) = (100, 400, 50, 300);
    let series = Signal::paper_sine()
        .generate(wash + train + forced + 1, 0.1, 7)
        .unwrap()
        .pressure_mpa;
    let reset = RigReset {
        seed: 3,
        tau_s: Some(0.1),
        load_n: Some(100.0),
    };

    // Experiment path.
    let mut twin = PamTwin::with_defaults(0);
    twin.reset(&reset).unwrap();
    let settings = ClosedLoopSettings {
        wash,
        train,
        forced,
        closed,
        ..Default::default()
    };
    let mut lp = settings.new_loop(&twin).unwrap();
    let mut data = RidgeData::new(lp.multiplexer().dim(), 1);
    let block = ForcedBlock {
        wash,
        train,
        load_n: Some(100.0),
    };
    protocol::collect_teacher_forced(&mut lp, &mut twin, &series, block, &mut data, &NoProgress).unwrap();
    lp.set_readout(data.train(&Lambda::Fixed(1e-4)).unwrap().readout)
        .unwrap();
    let mut expected = Vec::new();
    for i in 0..forced {
        lp.step(&mut twin, Drive::Open(series[wash + train + i]), None).unwrap();
    }
    let ramp = LoadSchedule {
        start_n: 100.0,
        stop_n: 120.0,
        step_n: 5.0,
        every_steps: 100,
    };
    for i in 0..closed as u64 {
        expected.push(lp.step(&mut twin, Drive::Closed, ramp.change_at(i)).unwrap().u_mpa);
    }

    // Engine path.
    let mut twin = PamTwin::with_defaults(0);
    twin.reset(&reset).unwrap();
    let mut e = Engine::new(&[twin.info().clone()], config()).unwrap();
    let phases = [
        PhaseSpec::new(PhaseKind::Washout, wash as u64, "w")
            .with_signal(series.clone(), 0)
            .with_load(LoadSchedule::constant(100.0)),
        PhaseSpec::new(PhaseKind::Collect, train as u64, "c").with_signal(series.clone(), wash),
    ];
    for p in &phases {
        e.begin_phase(p).unwrap();
        for i in 0..p.steps {
            e.step(&mut [&mut twin], p, i).unwrap();
        }
    }
    e.train(None).unwrap();
    let open = PhaseSpec::new(PhaseKind::Open, forced as u64, "o").with_signal(series.clone(), wash + train);
    e.begin_phase(&open).unwrap();
    for i in 0..open.steps {
        e.step(&mut [&mut twin], &open, i).unwrap();
    }
    let close = PhaseSpec::new(PhaseKind::Closed, closed as u64, "z").with_load(ramp);
    e.begin_phase(&close).unwrap();
    let got: Vec<f64> = (0..close.steps)
        .map(|i| e.step(&mut [&mut twin], &close, i).unwrap().u_mpa[0])
        .collect();
    assert_eq!(
        got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        expected.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
}

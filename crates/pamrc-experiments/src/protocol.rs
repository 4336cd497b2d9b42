//! Building blocks shared by the experiments: stepping a [`ReservoirLoop`] with progress,
//! teacher-forced collection and training (spec 2), and the closed-loop settings of the
//! paper.

use pamrc_core::reservoir::ridge::DEFAULT_LAMBDA;
use pamrc_core::reservoir::{
    Drive, Lambda, Multiplexer, ReservoirLoop, RidgeData, StepRecord, Trained, PAPER_CLAMP_MPA,
};
use pamrc_core::rig::Rig;

use super::{ExperimentError, Progress};

/// All four sensors of the twin, the state of the paper's closed-loop tasks (20 variables).
pub const ALL_SENSORS: [&str; 4] = ["pressure", "length", "load", "resistance"];

/// The sensor sets the closed-loop experiments compare (issue 25: the paper does not say
/// which sensors feed its closed loop; its IPC uses all four, its length emulation pressure
/// and resistance with and without the load).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum SensorSet {
    /// Pressure, length, load and resistance (20 variables).
    All,
    /// Pressure and resistance (10 variables).
    PressureResistance,
    /// Every sensor but the load cell: pressure, length, resistance (15 variables).
    NoLoad,
}

impl SensorSet {
    /// Every set, in table order.
    pub const ALL_SETS: [SensorSet; 3] = [SensorSet::All, SensorSet::PressureResistance, SensorSet::NoLoad];

    /// The sensors of the set.
    pub fn sensors(self) -> &'static [&'static str] {
        match self {
            SensorSet::All => &ALL_SENSORS,
            SensorSet::PressureResistance => &["pressure", "resistance"],
            SensorSet::NoLoad => &["pressure", "length", "resistance"],
        }
    }

    /// Its name on the command line and in `results.json`.
    pub fn name(self) -> &'static str {
        match self {
            SensorSet::All => "all",
            SensorSet::PressureResistance => "pressure+resistance",
            SensorSet::NoLoad => "no-load",
        }
    }

    /// The set of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL_SETS.into_iter().find(|s| s.name() == name)
    }
}

/// Steps between progress updates.
const PROGRESS_EVERY: usize = 250;

/// Sizes and readout settings of the teacher-forced closed-loop tasks (spec 2).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopSettings {
    /// Sensors in the state.
    pub sensors: Vec<String>,
    /// N_wash [P].
    pub wash: usize,
    /// N_train [P].
    pub train: usize,
    /// Teacher-forced steps after training, before closing the loop [P].
    pub forced: usize,
    /// Closed-loop steps [A].
    pub closed: usize,
    /// Ridge parameter (spec 2 default 1e-4).
    pub lambda: Lambda,
    /// Eq. 6 clamp, MPa.
    pub clamp_mpa: [f64; 2],
}

impl Default for ClosedLoopSettings {
    fn default() -> Self {
        Self {
            sensors: ALL_SENSORS.iter().map(|s| s.to_string()).collect(),
            wash: 1000,
            train: 4000,
            forced: 1000,
            closed: 2000,
            lambda: Lambda::Fixed(DEFAULT_LAMBDA),
            clamp_mpa: PAPER_CLAMP_MPA,
        }
    }
}

impl ClosedLoopSettings {
    /// A loop over this state on `rig`.
    pub fn new_loop(&self, rig: &dyn Rig) -> Result<ReservoirLoop, ExperimentError> {
        let names: Vec<&str> = self.sensors.iter().map(String::as_str).collect();
        Ok(ReservoirLoop::new(
            Multiplexer::new(rig.info(), &names)?,
            self.clamp_mpa,
        )?)
    }
}

/// Steps `lp` on `rig` `steps` times: u from `drive(i)`, load change from `load(i)`; calls
/// `each(i, record, x_n)` after every step with the step's state x_n.
pub fn drive(
    lp: &mut ReservoirLoop,
    rig: &mut dyn Rig,
    steps: usize,
    progress: &dyn Progress,
    mut drive: impl FnMut(usize) -> Drive,
    mut load: impl FnMut(usize) -> Option<f64>,
    mut each: impl FnMut(usize, &StepRecord, &[f64]) -> Result<(), ExperimentError>,
) -> Result<(), ExperimentError> {
    for i in 0..steps {
        let rec = lp.step(rig, drive(i), load(i))?;
        each(i, &rec, lp.state())?;
        if (i + 1) % PROGRESS_EVERY == 0 {
            progress.advance(PROGRESS_EVERY as u64);
        }
    }
    progress.advance((steps % PROGRESS_EVERY) as u64);
    Ok(())
}

/// One teacher-forced block: washout, then training steps, at a load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcedBlock {
    /// Steps driven but not used.
    pub wash: usize,
    /// Steps whose (x_n, p*_{n+1}) are collected.
    pub train: usize,
    /// Load set at the block's first step, N (`None`: unchanged).
    pub load_n: Option<f64>,
}

/// Teacher forcing (spec 2): drives u_n = p*_n for `wash + train` steps from `targets[0]`
/// and adds (x_n, p*_{n+1}) for the last `train` steps to `data` (the readout learns the
/// next command). `targets` needs `wash + train + 1` values.
pub fn collect_teacher_forced(
    lp: &mut ReservoirLoop,
    rig: &mut dyn Rig,
    targets: &[f64],
    block: ForcedBlock,
    data: &mut RidgeData,
    progress: &dyn Progress,
) -> Result<(), ExperimentError> {
    let ForcedBlock { wash, train, load_n } = block;
    if targets.len() < wash + train + 1 {
        return Err(ExperimentError::Invalid(format!(
            "teacher forcing needs {} target values, got {}",
            wash + train + 1,
            targets.len()
        )));
    }
    drive(
        lp,
        rig,
        wash + train,
        progress,
        |i| Drive::Open(targets[i]),
        |i| if i == 0 { load_n } else { None },
        |i, _, x| {
            if i >= wash {
                // The last 10% of the block is the validation block of Lambda::Validate;
                // a fixed λ trains on all of it.
                data.push_split(i - wash, train, x, &[targets[i + 1]]);
            }
            Ok(())
        },
    )
}

/// Teacher forcing as [`collect_teacher_forced`], then training with `settings.lambda`.
pub fn teacher_force_and_train(
    lp: &mut ReservoirLoop,
    rig: &mut dyn Rig,
    targets: &[f64],
    settings: &ClosedLoopSettings,
    load_n: Option<f64>,
    progress: &dyn Progress,
) -> Result<Trained, ExperimentError> {
    let mut data = RidgeData::new(lp.multiplexer().dim(), 1);
    let block = ForcedBlock {
        wash: settings.wash,
        train: settings.train,
        load_n,
    };
    collect_teacher_forced(lp, rig, targets, block, &mut data, progress)?;
    let trained = data.train(&settings.lambda)?;
    lp.set_readout(trained.readout.clone())?;
    Ok(trained)
}

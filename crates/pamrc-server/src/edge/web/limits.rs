//! Every limit of the dashboard, with the reason beside it.

use std::time::Duration;

/// Live frames go out at most this often: 20 frames/s looks continuous, and batching
/// ~1,000 steps of a fast session into one frame is what keeps a browser's CPU low.
pub const FRAME_INTERVAL: Duration = Duration::from_millis(50);
/// Points of a session's time series per frame (the server decimates evenly to this):
/// 1,000 points/s is more than a 1,000-pixel plot of the last few seconds can show.
pub const SESSION_POINTS_PER_FRAME: usize = 50;
/// Steps of a rig's samples per frame (each with all L x M sub-samples): 100 steps/s, all
/// of a realtime rig (τ = 0.1 s: 10 steps/s), and a readable trace of a lockstep one.
pub const RIG_STEPS_PER_FRAME: usize = 5;
/// Frames a feed keeps for clients that join (10 s at 20 frames/s): a page opened mid-run
/// shows the last seconds at once.
pub const HISTORY_FRAMES: usize = 200;
/// Frames in a feed's broadcast channel: a client task more than this behind skips.
pub const FEED_BUFFER_FRAMES: usize = 64;
/// Events queued for one client before it skips frames: 16 frames = 0.8 s of slack for a
/// busy browser, after which it is told how many steps it missed.
pub const CLIENT_QUEUE: usize = 16;
/// The overview is re-sent at least this often (steps, loads and rates move).
pub const OVERVIEW_INTERVAL: Duration = Duration::from_secs(1);
/// ... and at most this often, when rigs or sessions change.
pub const OVERVIEW_MIN_INTERVAL: Duration = Duration::from_millis(250);
/// Socket send buffer of a dashboard connection, bytes (the kernel doubles it): about a
/// second of a session's frames, so a stalled client is noticed quickly.
pub const SEND_BUFFER_BYTES: usize = 64 * 1024;
/// Live streams open at once; more get 503 with this number in the message.
pub const MAX_LIVE_CLIENTS: usize = 256;
/// Comment lines keep idle streams open through proxies.
pub const KEEP_ALIVE: Duration = Duration::from_secs(15);
/// Bytes of one request head (request line and headers; hyper's buffer): a dashboard
/// request has well under 4 kB; a session cookie is 64 bytes.
pub const MAX_REQUEST_HEAD_BYTES: usize = 64 * 1024;
/// How long open requests may run after the shutdown signal (live streams end at once).
pub const HTTP_DRAIN: Duration = Duration::from_secs(2);
/// How long joining a live stream may wait to hand a new client its history and snapshot.
pub const JOIN_TIMEOUT: Duration = Duration::from_secs(2);
/// A dashboard login lasts at most this long (never past its key's expiry): a working day
/// and then some; the key logs in again.
pub const LOGIN_TTL: Duration = Duration::from_secs(12 * 3600);
/// Logins held at once (each a few hundred bytes in memory); more get 503 until some end.
pub const MAX_LOGINS: usize = 10_000;
/// Bytes of a login request (an API key is 58 characters; JSON around it).
pub const LOGIN_BODY_BYTES: usize = 4096;
/// Discarded steps of the recordings page's diagram unless the request says otherwise
/// (the live diagram's, [`crate::domain::sessions::live::LIVE_DISCARD_STEPS`]).
pub const DEFAULT_DISCARD_STEPS: u64 = crate::domain::sessions::live::LIVE_DISCARD_STEPS as u64;

//! Store rows ⇄ proto messages of the queue.

use prost::Message;

use crate::base::model::{item_name, ItemState};
use crate::state::store::queue::{ItemRow, TransitionRow};
use pamrc_proto::v1;

/// The phase results as stored (a `QueueItem` holding only its results, protobuf).
pub fn encode_results(results: &[v1::PhaseResult]) -> Vec<u8> {
    v1::QueueItem {
        results: results.to_vec(),
        ..v1::QueueItem::default()
    }
    .encode_to_vec()
}

/// The phase results of stored bytes (none if they do not decode).
pub fn decode_results(bytes: &[u8]) -> Vec<v1::PhaseResult> {
    if bytes.is_empty() {
        return Vec::new();
    }
    v1::QueueItem::decode(bytes).map(|i| i.results).unwrap_or_default()
}

/// The proto message of a stored item (without its protocol); `position` as computed by
/// the scheduler, `done_steps` as of its last progress.
pub fn item_proto(row: &ItemRow, position: u32, done_steps: u64) -> v1::QueueItem {
    let done_steps = if row.state == ItemState::Done {
        row.total_steps
    } else {
        done_steps
    };
    v1::QueueItem {
        item_id: item_name(row.id),
        owner: row.owner.clone(),
        rig_ids: row.rigs.clone(),
        label: row.label.clone(),
        state: row.state.to_proto() as i32,
        position,
        submitted_unix_ms: row.submitted_unix_ms,
        started_unix_ms: row.started_unix_ms.unwrap_or(0),
        finished_unix_ms: row.finished_unix_ms.unwrap_or(0),
        session_id: row.session_id.clone(),
        recording_id: row.recording_id.clone(),
        results: decode_results(&row.results),
        error: row.error.clone(),
        total_steps: row.total_steps,
        done_steps,
        protocol: None,
        cancelled_by: row.cancelled_by.clone(),
        requested_rig_ids: row.requested.clone(),
    }
}

/// The proto message of a stored transition, with the item after it.
pub fn transition_proto(t: &TransitionRow, item: v1::QueueItem) -> v1::QueueTransition {
    v1::QueueTransition {
        seq: t.seq as u64,
        item_id: item_name(t.item_id),
        from: t.from.map_or(v1::QueueItemState::Unspecified, ItemState::to_proto) as i32,
        to: t.to.to_proto() as i32,
        time_unix_ms: t.time_unix_ms,
        reason: t.reason.clone(),
        item: Some(item),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_round_trip_bit_for_bit() {
        let r = vec![v1::PhaseResult {
            index: 2,
            label: "train".into(),
            train: Some(v1::TrainResponse {
                train_nmse: vec![0.1 + 0.2],
                validation_nmse: None,
                lambda: 1e-4,
                rows: 300,
            }),
            nmse: Some(f64::MIN_POSITIVE),
            ..v1::PhaseResult::default()
        }];
        assert_eq!(decode_results(&encode_results(&r)), r);
        assert!(decode_results(&[]).is_empty());
    }
}

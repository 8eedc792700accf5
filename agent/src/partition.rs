//! Partitions of the members into coalitions, in the wire representation: entry k is the
//! coalition of the k-th member; [`VOID`] is S_0, `j + 1` is task j.

/// Coalition index of one member.
pub type Slot = u16;
/// A partition Π over the members.
pub type Partition = Vec<Slot>;
/// The void coalition S_0 ("not work any task").
pub const VOID: Slot = 0;

/// Slot of task `j`.
pub fn task_slot(j: usize) -> Slot {
    (j + 1) as Slot
}

/// Task of a slot, if any.
pub fn slot_task(s: Slot) -> Option<usize> {
    (s != VOID).then(|| s as usize - 1)
}

/// Members of task `j`.
pub fn members_of(p: &Partition, j: usize) -> Vec<usize> {
    p.iter()
        .enumerate()
        .filter(|(_, &s)| s == task_slot(j))
        .map(|(i, _)| i)
        .collect()
}

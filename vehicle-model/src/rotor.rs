//! OWNER: physics helper.

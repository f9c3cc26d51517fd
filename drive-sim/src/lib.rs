//! pushsense drive simulator (work in progress: see issue "drive-sim").

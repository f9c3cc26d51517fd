//! pushsense runtime core (work in progress: see issue "runtime core").
#![no_std]

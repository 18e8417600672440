//! Reports on paper: the PDF drawing layer the station's reports share, the
//! per-hole weld report and the calibration report.

pub mod calibration;
pub mod pdf;
pub mod welds;

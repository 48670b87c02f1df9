#pragma once
// Opening the volume a config names: its format (volume.format, or from the file name), and the
// reader for it (render/*_volume.h; docs/formats.md says what each accepts).

#include "render/volume_source.h"

#include <memory>
#include <optional>
#include <string>
#include <string_view>

namespace tessera::cli {

enum class VolumeFormat { Raw, Nrrd, Nifti, Hdf5, Bricked };

// "raw", "nrrd", "nifti", "hdf5", "bricked".
std::string_view to_string(VolumeFormat format);
std::optional<VolumeFormat> parse_volume_format(std::string_view name);
// From the file name: .raw, .nrrd/.nhdr, .nii/.nii.gz, .h5/.hdf5, .tsb; nullopt otherwise.
std::optional<VolumeFormat> format_from_path(const std::string& path);

// Opens a file with a header (every format but raw): the reader validates the file and knows
// dims, type and spacing. `dataset` is the HDF5 dataset path (ignored by the other formats).
// Throws InputError naming the file for a bad file.
// `source` with its spacing replaced by `spacing` (a file that has none, given in the config):
// the voxels are read by `source` as they are.
std::shared_ptr<render::VolumeSource> with_spacing(std::shared_ptr<render::VolumeSource> source,
                                                   render::Vec3 spacing);

std::shared_ptr<render::VolumeSource> open_volume_file(VolumeFormat format, const std::string& path,
                                                       const std::string& dataset);

}  // namespace tessera::cli

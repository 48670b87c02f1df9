// The tessera command line. Exit codes: 0 success, 2 input error (config, flags, files), 1 any
// other failure. With several MPI ranks, a failure on any rank logs the message (rank named) and
// ends the whole job with MPI_Abort, so no peer is left waiting.

#include "cli/convert_command.h"
#include "cli/logging.h"
#include "cli/render_command.h"
#include "composite/mpi_transport.h"
#include "runtime/check.h"
#include "runtime/input_error.h"
#include "runtime/interrupt.h"
#include "runtime/log.h"

#include <malloc.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <memory>
#include <thread>

namespace {

void abort_hook() {
    if (tessera::composite::MpiSession::is_active()) tessera::composite::MpiSession::abort(1);
}

// Ends the job after an error on this rank. With one rank, returns the exit code; with several,
// aborts every rank. `everywhere`: every rank hit the same error (e.g. the config): then rank 0
// reports it and the others give it a moment to do so before aborting.
int fail(tessera::composite::MpiSession& session, int code, const std::string& message,
         bool everywhere) {
    // An error every rank is likely to hit (the config's) is printed by rank 0 alone: the others
    // wait 2 s first, in which rank 0's abort ends them. If rank 0 did not hit it (a file missing
    // on one node only), the rank is still alive then and prints its reason itself: no rank ends
    // a job without one on stderr.
    if (everywhere && session.world_rank() != 0 && session.world_size() > 1)
        std::this_thread::sleep_for(std::chrono::seconds(2));
    tessera::logger("cli")->error("{}", message);
    tessera::logger("cli")->flush();
    std::fprintf(stderr, "tessera: rank %d: %s\n", session.world_rank(), message.c_str());
    std::fflush(stderr);
    if (session.world_size() == 1) return code;
    tessera::composite::MpiSession::abort(code);
}

// `tessera render`: its flags fill `render`.
CLI::App* add_render_command(CLI::App& app, tessera::cli::RenderOptions& render) {
    CLI::App* render_cmd =
        app.add_subcommand("render", "Render one frame (or an orbit) of a volume");
    render_cmd->fallthrough();  // --log-level may follow the subcommand too
    render_cmd
        ->add_option("config", render.config, "TOML config file (see configs/ and docs/config.md)")
        ->required();
    render_cmd->add_option(
        "-o,--output", render.output,
        "Output image: .png (8-bit RGB over the background) or .exr (float RGBA); "
        "a name with %d (e.g. frame_%04d.png) writes every frame of an orbit");
    render_cmd->add_option(
        "--set", render.sets,
        "Override a config key: section.key=value, value in TOML syntax "
        "(e.g. --set decomposition.block_size=[64,64,64] --set image.width=800)");
    render_cmd->add_option("--stats", render.stats,
                           "Write per-frame and per-rank statistics as JSON");
    render_cmd->add_option(
        "--trace", render.trace,
        "Write a Chrome trace / Perfetto JSON of every task (one process per rank, "
        "one thread per worker and I/O thread, one for the MPI progress agent)");
    render_cmd
        ->add_option(
            "--orbit", render.orbit_frames,
            "Render a turntable of N frames around camera.look_at (as [camera.orbit] frames)")
        ->check(CLI::Range(1, 1000000));
    render_cmd->add_option(
        "--timesteps", render.timesteps,
        "Render a time series: steps A, A+S, ... up to B (S defaults to 1), one frame each; "
        "volume.path names the step with a printf field (e.g. data/t_%04d.raw), and so may -o");

    return render_cmd;
}

// `tessera convert`: its flags fill `convert`.
CLI::App* add_convert_command(CLI::App& app, tessera::cli::ConvertOptions& convert) {
    CLI::App* convert_cmd = app.add_subcommand(
        "convert",
        "Write a volume as a bricked .tsb file (blocks contiguous, value ranges in the header) "
        "for out-of-core rendering (volume.mode = \"offline\")");
    convert_cmd->fallthrough();
    convert_cmd
        ->add_option("input", convert.input,
                     "Volume file (.raw, .nrrd, .nhdr, .nii, .nii.gz, .h5, .tsb) or a TOML config")
        ->required();
    convert_cmd
        ->add_option(
            "output", convert.output,
            "Output: a bricked volume (.tsb), or a raw copy (.raw, x fastest, little-endian)")
        ->required();
    convert_cmd
        ->add_option(
            "--block-size", convert.block_size,
            "Cells per block: N or X,Y,Z (default: the config's decomposition.block_size, or 64)")
        ->delimiter(',');
    convert_cmd->add_option("--dims", convert.dims, "Raw input: X,Y,Z voxels")->delimiter(',');
    convert_cmd->add_option("--type", convert.type, "Raw input: uint8, uint16 or float32");
    convert_cmd
        ->add_option("--spacing", convert.spacing,
                     "Raw input: X,Y,Z world distance between voxel centres (default 1,1,1)")
        ->delimiter(',');
    convert_cmd->add_option("--format", convert.format, "Input format if the name does not say it");
    convert_cmd->add_option("--dataset", convert.dataset, "HDF5 input: the 3D dataset's path");
    convert_cmd->add_option("--set", convert.sets,
                            "TOML input: override a config key (section.key=value)");
    convert_cmd->add_option("--threads", convert.threads, "Threads (0 = all cores)")
        ->check(CLI::Range(0, 1024));

    return convert_cmd;
}

}  // namespace

int main(int argc, char** argv) {
    // Partial images (hundreds of KiB) and frame buffers are allocated and freed every frame:
    // keep them on the heap instead of fresh mmap()s, whose page faults cost more than the
    // compositing itself.
    mallopt(M_MMAP_THRESHOLD, 256 << 20);
    mallopt(M_TRIM_THRESHOLD, 1 << 30);
    CLI::App app{
        "Tessera: task-based parallel volume rendering (run under mpirun for several ranks)"};
    app.require_subcommand(1);
    std::string log_level = "info";
    app.add_option("--log-level", log_level, "trace, debug, info, warn, error or off")
        ->capture_default_str();
    tessera::cli::RenderOptions render;
    CLI::App* render_cmd = add_render_command(app, render);
    tessera::cli::ConvertOptions convert;
    CLI::App* convert_cmd = add_convert_command(app, convert);

    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForAllHelp& e) {
        return app.exit(e);
    } catch (const CLI::ParseError& e) {
        app.exit(e);
        return 2;
    }

    tessera::set_abort_hook(abort_hook);
    std::unique_ptr<tessera::composite::MpiSession> session_holder;
    try {
        session_holder = std::make_unique<tessera::composite::MpiSession>(&argc, &argv);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "tessera: %s\n", e.what());
        if (tessera::composite::MpiSession::is_active()) tessera::composite::MpiSession::abort(1);
        return 1;
    }
    tessera::composite::MpiSession& session = *session_holder;
    // After MPI_Init, so that these handlers are the process's: SIGINT/SIGTERM remove the
    // temporary outputs and end the rank with 130/143; the launcher then ends the others.
    tessera::runtime::install_interrupt_handlers();
    try {
        tessera::cli::setup_logging(session.world_rank(), log_level);
    } catch (const tessera::InputError& e) {
        return fail(session, 2, e.what(), true);
    }
    try {
        if (*render_cmd) {
            tessera::cli::run_render(render, session);
        } else if (*convert_cmd) {
            tessera::cli::run_convert(convert, session.world_size());
        }
        session.barrier();  // non-spinning, so MPI_Finalize does not busy-wait for slow ranks
    } catch (const tessera::InputError& e) {
        // Config errors are the same on every rank; file errors may be on one rank only.
        const std::string what = e.what();
        const bool everywhere = what.find(render.config) == 0 || what.find("--set") == 0 ||
                                what.find("-o ") == 0 || what.find("--stats") == 0 ||
                                what.find("--timesteps") == 0 || what.find("--trace") == 0;
        return fail(session, 2, what, everywhere);
    } catch (const std::exception& e) {
        return fail(session, 1, e.what(), false);
    }
    return 0;
}

#include "composite/compositor.h"

#include "composite/bsp_renderer.h"
#include "composite/frame_renderer.h"

namespace tessera::composite {

std::optional<Scheme> parse_scheme(std::string_view name) {
    for (Scheme s : {Scheme::Task, Scheme::BspDirectSend, Scheme::BspBinarySwap}) {
        if (name == to_string(s)) return s;
    }
    return std::nullopt;
}

std::string_view to_string(Scheme scheme) {
    switch (scheme) {
        case Scheme::Task:
            return "task";
        case Scheme::BspDirectSend:
            return "bsp-direct-send";
        case Scheme::BspBinarySwap:
            return "bsp-binary-swap";
    }
    return "?";
}

std::unique_ptr<Compositor> make_compositor(Scheme scheme, CompositorParts p,
                                            std::vector<render::BlockData> local_blocks) {
    if (scheme == Scheme::Task) {
        return std::make_unique<FrameRenderer>(std::move(p.layout), std::move(p.holdings),
                                               std::move(local_blocks), p.transport, p.scheduler,
                                               p.device, p.output_rank, p.first_frame);
    }
    return std::make_unique<BspRenderer>(std::move(p.layout), std::move(p.holdings),
                                         std::move(local_blocks), p.transport, p.scheduler,
                                         p.device, scheme, p.output_rank);
}

std::unique_ptr<Compositor> make_offline_compositor(CompositorParts p,
                                                    const render::VolumeSource& source,
                                                    std::int64_t max_block_memory,
                                                    bool node_shared) {
    return std::make_unique<FrameRenderer>(std::move(p.layout), std::move(p.holdings), source,
                                           max_block_memory, p.transport, p.scheduler, p.device,
                                           p.output_rank, p.first_frame, node_shared);
}

WaitWiring::WaitWiring(Transport& transport, runtime::Scheduler& scheduler,
                       std::function<void()> on_idle)
    : transport_(transport), scheduler_(scheduler) {
    transport_.set_waiting_probe([this] { return scheduler_.sleeping_workers() > 0; });
    scheduler_.set_idle_hook([this, on_idle = std::move(on_idle)] {
        transport_.poke();
        if (on_idle) on_idle();
    });
}

WaitWiring::~WaitWiring() {
    scheduler_.set_idle_hook({});
    transport_.set_waiting_probe({});
}

}  // namespace tessera::composite

// RodSystem moved to rod_system.hpp; this name stays only until simulation.hpp and
// bindings/rod.cpp include that directly.
#pragma once

#include "endoarch/rod_system.hpp"

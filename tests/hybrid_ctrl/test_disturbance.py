"""Noise injection: the Gauss-Markov command disturbance and what a disturbed episode records."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from hybrid_ctrl.disturbance import CommandDisturbance, gauss_markov


def test_the_process_has_its_std_and_correlation_and_is_reproducible():
    sigma, tau, dt = 0.04, 0.3, 0.01
    n = gauss_markov(20000, 16, sigma, tau, dt, seed=3)
    assert n.std() == pytest.approx(sigma, rel=0.05)
    a = np.exp(-dt / tau)
    lag1 = np.mean(n[1:] * n[:-1]) / np.mean(n * n)
    assert lag1 == pytest.approx(a, abs=0.01)
    np.testing.assert_array_equal(n, gauss_markov(20000, 16, sigma, tau, dt, seed=3))
    assert not np.array_equal(n, gauss_markov(20000, 16, sigma, tau, dt, seed=4))


def test_the_system_adds_the_sample_of_each_period():
    builder = DiagramBuilder()
    command = builder.AddSystem(ConstantVectorSource(np.arange(16.0)))
    noise = builder.AddSystem(CommandDisturbance(0.05, 0.2, 0.01, 0.5, seed=7))
    log = builder.AddSystem(VectorLogSink(16, 0.01))
    builder.Connect(command.get_output_port(), noise.get_input_port())
    builder.Connect(noise.get_output_port(), log.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.3)
    data = log.FindLog(simulator.get_context()).data().T
    samples = gauss_markov(int(np.ceil(0.5 / 0.01)) + 2, 16, 0.05, 0.2, 0.01, 7)
    # the log at t_k reads the sample held over the period before t_k (a zero-order hold)
    held = samples[np.maximum(np.arange(len(data)) - 1, 0)]
    np.testing.assert_allclose(data - np.arange(16.0), held, atol=1e-12)
    with pytest.raises(ValueError):
        CommandDisturbance(-1.0, 0.2, 0.01, 1.0, seed=0)


def test_a_disturbed_episode_records_the_undisturbed_command():
    from hybrid_ctrl.episode import run_episode
    from hybrid_ctrl.scenario import load_scenario
    from sims import scenario_path

    s = load_scenario(scenario_path("scripted"))  # the demonstrator alone
    s.recording = False
    s.duration = 0.6
    s.scripted.command_noise = 0.05
    noisy = run_episode(s, trial=0, record=True)["trajectory"]
    s.scripted.command_noise = 0.0
    clean = run_episode(s, trial=0, record=True)["trajectory"]
    np.testing.assert_allclose(noisy["q_commanded"], clean["q_commanded"])  # the demonstrator's own command
    assert np.abs(noisy["q_measured"] - clean["q_measured"]).max() > 0.01  # the hand was disturbed

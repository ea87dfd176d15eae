"""What several test modules share: data writers, fakes of the simulator, the plane site, real data."""
